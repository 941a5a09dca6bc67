"""``one_blas_thread``: numpy's BLAS on one thread inside the block, as many as before after it; the fitter uses it."""

from __future__ import annotations

import contextlib

import numpy as np
from threadpoolctl import threadpool_info

import nocs_studio.geometry.similarity as similarity
from benchmarks.fit import make_box_problem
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


def test_the_fitter_runs_on_one_blas_thread(monkeypatch):
    seen = []

    @contextlib.contextmanager
    def recording():
        with one_blas_thread():
            seen.append(_blas_threads())
            yield

    monkeypatch.setattr(similarity, "one_blas_thread", recording)
    problem = make_box_problem(np.random.default_rng(0))
    similarity.fit_similarity(problem.nocs, problem.points, rng=0)
    assert len(seen) == 1 and set(seen[0]) == {1}
