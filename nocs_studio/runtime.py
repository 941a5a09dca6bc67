"""Thread settings for per-frame work on many small arrays.

The fitter's products are (3k x 3) @ (3 x N): memory-bound and far too small for threads. OpenBLAS
still splits them over all cores from N of a few thousand on, and a thread that waits for a busy
core stalls the whole product. On this project's 2-core machine the 16 fits of a 640x480 frame took
105 ms with OpenBLAS's 2 threads and 67 ms with one while another process kept a core busy, and
59 against 62 ms on an idle machine (measured side by side, issue 4 notes): one thread costs
nothing when the machine is free and saves a third when it is not (a viewer beside a training run).
``one_blas_thread`` limits numpy's BLAS to one thread for a block of code (threadpoolctl, about
10 us per use). Hold it over a whole loop of fits rather than per fit where torch runs in the same
loop: every restore of the count sets OpenBLAS's workers spinning for a while (about 0.1 s) on the
cores the next network call needs (``Predictor.predict_batch``: 240 -> 160 ms a 640x480 frame with
2 torch threads, measured side by side).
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
