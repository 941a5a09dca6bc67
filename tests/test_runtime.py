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


def test_the_predictor_keeps_one_blas_limit_over_network_and_fits(monkeypatch):
    # One limit for the whole frame: restoring the count after every fit would leave OpenBLAS's
    # workers spinning on the cores the next network call needs.
    import torch

    from nocs_studio.geometry import Intrinsics
    from nocs_studio.model import build_model
    from nocs_studio.pipeline import Predictor

    from threadpoolctl import threadpool_limits

    torch.manual_seed(0)
    predictor = Predictor(build_model("cpu", min_size=48, max_size=64, box_score_thresh=0.0), device="cpu",
                          batch_size=2)
    seen = []

    def recording(method):
        def call(*args):
            seen.append((method.__name__, _blas_threads()))
            return method(*args)
        return call

    monkeypatch.setattr(predictor, "detect", recording(predictor.detect))
    monkeypatch.setattr(predictor, "fit", recording(predictor.fit))
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(3)]
    np.ones((2, 2)) @ np.ones((2, 2))  # numpy's BLAS is loaded
    with threadpool_limits(limits=2, user_api="blas"):  # more than one outside, on any machine
        before = _blas_threads()
        predictor.predict_batch(frames, [np.full((48, 64), 0.8, np.float32)] * 3, Intrinsics(60, 60, 32, 24, 64, 48))
        assert _blas_threads() == before
    assert set(before) == {2}
    assert [name for name, _ in seen] == ["detect", "fit", "fit", "detect", "fit"]
    assert all(set(threads) == {1} for _, threads in seen)
