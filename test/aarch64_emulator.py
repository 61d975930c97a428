"""Cross-compile a C function for aarch64 (zig's clang) and call it in an emulated CPU (unicorn).

The package's C lookup operator has a NEON path for the Jetson; this lets the tests run that
path on an x86 CI machine. Only self-contained functions (no libc calls, no globals written)
can be called: the image is linked without a C library and loaded as it is.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

#: Where the emulated call's memory lives: code at the linker's default base, data here.
_DATA, _DATA_SIZE = 0x2000_0000, 0x0100_0000
_STACK, _STACK_SIZE = 0x3000_0000, 0x0010_0000
_RETURN = 0x3F00_0000  # the link register points here; reaching it ends the call
_PAGE = 0x1000


def have_toolchain() -> bool:
    """True when ziglang, unicorn and pyelftools are installed."""
    try:
        import elftools  # noqa: F401
        import unicorn  # noqa: F401
        import ziglang  # noqa: F401
    except ImportError:
        return False
    return True


def build(source: Path, entry: str, out_dir: Path) -> Path:
    """``source`` compiled with -O2 (as the package builds it) and linked for aarch64 Linux."""
    zig = [sys.executable, "-m", "ziglang", "cc", "-target", "aarch64-linux-musl"]
    obj, elf = out_dir / "code.o", out_dir / "code.elf"
    flags = ["-O2", "-fno-stack-protector", "-ffunction-sections", "-fdata-sections"]
    for cmd in (
        [*zig, *flags, "-c", str(source), "-o", str(obj)],
        [
            *zig,
            "-nostdlib",
            "-static",
            "-Wl,--gc-sections",
            f"-Wl,-e,{entry}",
            str(obj),
            "-o",
            str(elf),
        ],
    ):
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
        if run.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed: {run.stderr[-2000:]}")
    return elf


class Aarch64Function:
    """One function of an aarch64 ELF image, callable with integer and buffer arguments."""

    def __init__(self, elf_path: Path, name: str) -> None:
        from elftools.elf.elffile import ELFFile
        from unicorn import UC_ARCH_ARM64, UC_MODE_ARM, Uc
        from unicorn.arm64_const import UC_ARM64_REG_CPACR_EL1

        self._uc = Uc(UC_ARCH_ARM64, UC_MODE_ARM)
        with open(elf_path, "rb") as f:
            elf = ELFFile(f)
            if elf["e_machine"] != "EM_AARCH64":
                raise ValueError(f"{elf_path} is not an aarch64 image: {elf['e_machine']}")
            for seg in elf.iter_segments():
                if seg["p_type"] != "PT_LOAD":
                    continue
                lo = seg["p_vaddr"] & ~(_PAGE - 1)
                hi = -(-(seg["p_vaddr"] + seg["p_memsz"]) // _PAGE) * _PAGE
                self._uc.mem_map(lo, hi - lo)
                self._uc.mem_write(seg["p_vaddr"], seg.data())
            symbols = {
                s.name: s["st_value"] for s in elf.get_section_by_name(".symtab").iter_symbols()
            }
        self.symbols = symbols
        self._entry = symbols[name]
        for base, size in ((_DATA, _DATA_SIZE), (_STACK, _STACK_SIZE), (_RETURN, _PAGE)):
            self._uc.mem_map(base, size)
        self._uc.reg_write(UC_ARM64_REG_CPACR_EL1, 3 << 20)  # FP and Advanced SIMD on

    def call(self, *args: int | np.ndarray) -> tuple[int, list[np.ndarray]]:
        """Call with up to 8 arguments: ints as they are, arrays copied into the emulated
        memory (64-byte aligned, followed by 64 guard bytes) and passed as pointers.

        Returns the function's x0 and each array argument as the emulated memory holds it after
        the call, with its guard bytes (so a write past the end shows).
        """
        from unicorn.arm64_const import (
            UC_ARM64_REG_LR,
            UC_ARM64_REG_PC,
            UC_ARM64_REG_SP,
            UC_ARM64_REG_X0,
        )

        if len(args) > 8:
            raise ValueError("at most 8 arguments (x0-x7)")
        where, values, offset = [], [], 0
        for arg in args:
            if isinstance(arg, np.ndarray):
                data = np.ascontiguousarray(arg).tobytes() + b"\xa5" * 64
                if offset + len(data) > _DATA_SIZE:
                    raise ValueError("the arrays do not fit the emulated data region")
                self._uc.mem_write(_DATA + offset, data)
                where.append((_DATA + offset, len(data)))
                values.append(_DATA + offset)
                offset += -(-len(data) // 64) * 64
            else:
                values.append(int(arg))
        for k, v in enumerate(values):  # x0..x7 are consecutive register ids
            self._uc.reg_write(UC_ARM64_REG_X0 + k, v)
        self._uc.reg_write(UC_ARM64_REG_SP, _STACK + _STACK_SIZE - 256)
        self._uc.reg_write(UC_ARM64_REG_LR, _RETURN)
        self._uc.emu_start(self._entry, _RETURN, timeout=60_000_000)  # microseconds
        if self._uc.reg_read(UC_ARM64_REG_PC) != _RETURN:  # a timeout stops it silently
            raise TimeoutError("the emulated call did not return within 60 s")
        out: list[np.ndarray] = []
        for addr, size in where:
            out.append(np.frombuffer(bytes(self._uc.mem_read(addr, size)), np.uint8).copy())
        return self._uc.reg_read(UC_ARM64_REG_X0), out
