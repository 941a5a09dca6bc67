"""Process tuning for per-frame work on many small arrays: the allocator and BLAS threads.

**Freed memory.** Per frame, the network and the fitter allocate and free many arrays of a few
hundred KiB to a few MiB (feature maps, pasted crops, RANSAC residuals). glibc serves blocks above
its dynamic mmap threshold with a fresh ``mmap`` and unmaps them on free, and trims the heap's top
when more than its trim threshold is free, so the next frame page-faults the same memory in again.
``keep_freed_memory`` raises both thresholds so that the memory stays mapped for reuse; the cost is
that up to ``TRIM_THRESHOLD_BYTES`` of freed heap stays resident. Only glibc has ``mallopt``;
elsewhere it does nothing, and ``NOCS_STUDIO_KEEP_FREED_MEMORY=0`` turns it off (the baseline of
``nocs-studio bench infer``).

**BLAS threads.** The fitter's products are (3k x 3) @ (3 x N): memory-bound and far too small
for threads. OpenBLAS still splits them over all cores from N of a few thousand on, and its idle
threads spin afterwards, taking the cores from torch's next layer: on this project's 2-core
machine a 20,000-point fit took 16 ms with 2 BLAS threads and 2.7 ms with one (under load from a
training process). ``one_blas_thread`` limits numpy's BLAS to one thread for a block of code
(threadpoolctl, about 10 us per use).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import os
import sys

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

MMAP_THRESHOLD_BYTES = 32 * 2**20
"""Blocks at least this large still get their own mapping (glibc's ceiling on 64-bit is 32 MiB)."""

TRIM_THRESHOLD_BYTES = 512 * 2**20
"""Free memory at the heap's top beyond this is returned to the system."""

_tuned: bool | None = None


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process, once; True when they were set.

    Setting them also turns off glibc's dynamic adjustment of the thresholds (mallopt(3)).
    """
    global _tuned
    if _tuned is None:
        _tuned = _set_thresholds()
    return _tuned


def _set_thresholds() -> bool:
    if os.environ.get("NOCS_STUDIO_KEEP_FREED_MEMORY", "1") == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and other libcs have no mallopt
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))


@functools.lru_cache(maxsize=1)
def _blas_controller():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()  # finds the BLAS libraries loaded now (numpy's is, by the caller)


def one_blas_thread() -> contextlib.AbstractContextManager:
    """A context in which numpy's BLAS runs on one thread (restored on exit)."""
    return _blas_controller().limit(limits=1, user_api="blas")
