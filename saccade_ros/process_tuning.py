"""Process-wide tuning of a node (no ROS): glibc's treatment of frame-sized blocks, CPU pinning.

Both act on the whole process, so a node calls them once at start-up, after reading its
parameters and before its model and first frame (``yolo_detector``'s ``frame_memory`` and
``cpu_affinity`` parameters).
"""

from __future__ import annotations

import ctypes
import os

#: ``mallopt`` parameters (glibc's malloc.h).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3

#: frame_memory mode -> (M_MMAP_THRESHOLD, M_TRIM_THRESHOLD) in bytes; None: glibc's default.
FRAME_MEMORY: dict[str, tuple[int, int] | None] = {
    # Blocks up to 32 MB (glibc's maximum: a 4K RGBA frame) from the heap, and the heap not
    # trimmed below 256 MB of free space: a freed frame's pages serve the next one.
    "reuse": (32 << 20, 256 << 20),
    # Blocks from 256 KiB mmapped, so each freed frame goes back to the OS at once.
    "release": (256 << 10, 128 << 10),
    "glibc": None,
}


def check_cpu_affinity(cpus: list[int] | tuple[int, ...]) -> tuple[int, ...]:
    """The ``cpu_affinity`` CPU ids, sorted; ValueError for an id this machine does not have."""
    ids = tuple(sorted({int(c) for c in cpus}))
    count = os.cpu_count() or 1
    wrong = [c for c in ids if not 0 <= c < count]
    if wrong:
        raise ValueError(f"CPUs {wrong} do not exist here (CPU ids 0-{count - 1})")
    return ids


def pin_threads(cpus: tuple[int, ...]) -> bool:
    """Run every thread of this process, and the threads they start later, on ``cpus``.

    Linux only (``sched_setaffinity`` per thread id in ``/proc/self/task``: the middleware's
    threads exist before the node's parameters are read). Returns False where nothing was
    set: no CPUs given, or no per-thread affinity on this OS; OSError when the OS refuses
    them (e.g. none of them in this container's cpuset).
    """
    if not cpus or not hasattr(os, "sched_setaffinity") or not os.path.isdir("/proc/self/task"):
        return False
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except ProcessLookupError:  # a thread that ended meanwhile
            continue
    return True


def set_frame_memory(mode: str) -> bool:
    """Tell glibc how to treat frame-sized blocks (process-wide; call before the first frame).

    glibc's default adapts: after the first large block is freed, later ones come from the
    heap, but the heap is trimmed back to the OS whenever more than twice that size lies
    free at its top. A node that frees two 720p buffers per frame (the received bytes and a
    middleware copy) crosses that each frame, so every next frame's 2.7 MB are page-faulted
    in again: ~3.5 ms per 1280x720 frame on the 2-core Xeon here (docs/perception.md).
    ``reuse`` keeps them, ``release`` always returns them. Returns False where nothing was
    set: ``glibc`` mode, or a C library without ``mallopt`` (musl, macOS).
    """
    if mode not in FRAME_MEMORY:
        raise ValueError(f"frame_memory must be one of {sorted(FRAME_MEMORY)}, got {mode!r}")
    values = FRAME_MEMORY[mode]
    if values is None:
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    mmap_threshold, trim_threshold = values
    return bool(mallopt(_M_MMAP_THRESHOLD, mmap_threshold)) and bool(
        mallopt(_M_TRIM_THRESHOLD, trim_threshold)
    )
