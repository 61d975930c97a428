"""Small C parts of the perception core, built with the system compiler on first use and cached.

Two sources live beside this module: ``lookup_op.c`` (the ONNX Runtime operators of
:mod:`saccade_ros.perception.silu_lookup`) and ``halve.c`` (the letterbox's exact 2x
downscale, :class:`Halve`). Each is compiled once per source and machine into the user cache
and checked against numpy before it is kept; without a compiler, or when a build fails or gives
a wrong result, the numpy path runs instead and the reason is kept for the start-up log.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

_LOG = logging.getLogger(__name__)

HALVE_SOURCE = Path(__file__).with_name("halve.c")


class NativeUnavailableError(RuntimeError):
    """A C part cannot be used here; the message says why."""


def digest(*parts: bytes) -> str:
    """A short hash of ``parts`` (length-prefixed, so that boundaries count)."""
    h = hashlib.sha256()
    for p in parts:
        h.update(len(p).to_bytes(8, "little"))
        h.update(p)
    return h.hexdigest()[:16]


def find_compiler() -> str | None:
    """The C compiler to build with: ``$CC``, else ``cc``, ``gcc`` or ``clang``."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def compile_shared(
    source: Path,
    cache_dir: Path,
    compiler: str | None,
    check: Callable[[Path], None],
    what: str,
    off_hint: str,
    error: type[Exception] = NativeUnavailableError,
) -> Path:
    """Compile ``source`` into ``cache_dir`` (once per source and machine); the library's path.

    ``check(library)`` runs on the fresh build and raises ``error`` when it computes wrong
    values: the library is then not kept, so no later start trusts it.

    Raises
    ------
    error
        No compiler (the message says how to install one or turn the part off: ``off_hint``),
        the build failed (the compiler's message included), or ``check`` failed.
    """
    code = source.read_bytes()
    lib = cache_dir / f"{source.stem}-{digest(code, platform.machine().encode())}.so"
    if lib.is_file():
        return lib
    if compiler is None:
        raise error(
            f"no C compiler (cc, gcc or clang; or set CC) to build {what};"
            f" install one (apt install gcc) or {off_hint}"
        )
    cache_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache_dir) as tmp:
        out = Path(tmp) / lib.name
        cmd = [compiler, "-O2", "-shared", "-fPIC", "-o", str(out), str(source), "-lm"]
        run = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if run.returncode != 0:
            raise error(f"building {what} failed ({' '.join(cmd)}): {run.stderr.strip()[-600:]}")
        check(out)
        os.replace(out, lib)  # atomic: a concurrent process sees the old or the new file
    return lib


def halve_reference(image: np.ndarray, order: tuple[int, ...]) -> np.ndarray:
    """What ``halve.c`` computes, in numpy: planes ``(len(order), h // 2, w // 2)``."""
    h, w = image.shape[0] // 2 * 2, image.shape[1] // 2 * 2
    blocks = image[:h, :w].astype(np.uint16).reshape(h // 2, 2, w // 2, 2, -1).sum(axis=(1, 3))
    return ((blocks + 2) >> 2).astype(np.uint8).transpose(2, 0, 1)[list(order)]


class Halve:
    """The letterbox's exact 2x downscale in C: ``halve(image, order, out)``.

    ``image`` is an (H, W, C) uint8 array whose rows may be padded but whose pixels are packed;
    ``out`` a (K, H // 2, W // 2) uint8 view (any plane and row strides, unit column stride)
    whose plane k gets channel ``order[k]``, as :func:`halve_reference`. Returns False (and
    writes nothing) for arrays of another layout, which the caller then resizes in numpy.
    """

    def __init__(self, library: Path) -> None:
        self.library = library
        self._fn = ctypes.CDLL(str(library)).saccade_halve
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]

    def __call__(
        self, image: np.ndarray, order: tuple[int, ...], out: np.ndarray, portable: bool = False
    ) -> bool:
        if (
            image.dtype != np.uint8
            or out.dtype != np.uint8
            or image.ndim != 3
            or out.ndim != 3
            or image.strides[1:] != (image.shape[2], 1)
            or out.strides[2] != 1
            or out.shape != (len(order), image.shape[0] // 2, image.shape[1] // 2)
            or not out.flags["WRITEABLE"]
            or any(not 0 <= k < image.shape[2] for k in order)
        ):
            return False
        geometry = np.array(
            [
                image.strides[0],
                image.shape[2],
                out.shape[1],
                out.shape[2],
                len(order),
                out.strides[0],
                out.strides[1],
            ],
            np.uint64,
        )
        order_arr = np.asarray(order, np.int32)
        self._fn(
            image.ctypes.data,
            geometry.ctypes.data,
            order_arr.ctypes.data,
            out.ctypes.data,
            int(portable),
        )
        return True

    def check(self) -> None:
        """Both paths against :func:`halve_reference` on odd-sized images of 1, 3 and 4
        channels; raises :class:`NativeUnavailableError` on any difference."""
        rng = np.random.default_rng(2)
        for channels, order in ((3, (2, 1, 0)), (3, (0, 1, 2)), (4, (0, 1, 2)), (1, (0,))):
            image = rng.integers(0, 256, (14, 2 * 37 + 1, channels), dtype=np.uint8)
            image[0, :64] = np.arange(64)[:, None] * 4 + np.arange(channels)  # every level
            want = halve_reference(image, order)
            for portable in (False, True):
                got = np.zeros_like(want)
                self(image, order, got, portable)
                if not np.array_equal(got, want):
                    path = "portable" if portable else "SIMD"
                    raise NativeUnavailableError(
                        f"the C 2x downscale built here gives wrong results ({path} path,"
                        f" {channels} channels); it is not used (please report your CPU and"
                        " compiler)"
                    )


def load_halve(cache_dir: Path) -> tuple[Halve | None, str]:
    """The C 2x downscale built (or cached) in ``cache_dir``, or None and the reason."""
    try:
        lib = compile_shared(
            HALVE_SOURCE,
            Path(cache_dir),
            find_compiler(),
            lambda path: Halve(path).check(),
            "the C 2x downscale",
            "ignore this (the numpy letterbox runs instead)",
        )
        return Halve(lib), ""
    except (NativeUnavailableError, OSError) as exc:
        return None, str(exc)
