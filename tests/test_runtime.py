"""``one_blas_thread``: numpy's BLAS on one thread inside the block, as many as before after it."""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_info

from nocs_studio.runtime import one_blas_thread


def _blas_threads() -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_one_blas_thread_inside_and_restored_after():
    np.ones((2, 2)) @ np.ones((2, 2))  # numpy's BLAS is loaded
    before = _blas_threads()
    assert before  # numpy links a BLAS here
    with one_blas_thread():
        assert _blas_threads() == [1] * len(before)
    assert _blas_threads() == before
