"""Thread settings for per-frame work on many small arrays.

The fitter's products are (3k x 3) @ (3 x N): memory-bound and far too small for threads. OpenBLAS
still splits them over all cores from N of a few thousand on, and its idle threads spin afterwards,
taking the cores from torch's next layer: on this project's 2-core machine a 20,000-point fit took
16 ms with 2 BLAS threads and 2.7 ms with one (under load from a training process), and a frame's
14 fits 150 ms against 54. ``one_blas_thread`` limits numpy's BLAS to one thread for a block of
code (threadpoolctl, about 10 us per use).
"""

from __future__ import annotations

import contextlib
import functools


@functools.lru_cache(maxsize=1)
def _blas_controller():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()  # finds the BLAS libraries loaded now (numpy's is, by the caller)


def one_blas_thread() -> contextlib.AbstractContextManager:
    """A context in which numpy's BLAS runs on one thread (its previous count restored on exit)."""
    return _blas_controller().limit(limits=1, user_api="blas")
