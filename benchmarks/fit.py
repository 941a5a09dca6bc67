"""``nocs-studio bench fit``: the similarity fitter's time per object and accuracy.

Data: boxes of random aspect, 0.1-0.3 m diagonal, random rotation, 0.5-1.0 m from the camera; 2000
points on the faces the camera sees (as a depth mask would give), 1.5 mm Gaussian depth noise along
the viewing ray, and a fraction of NOCS values replaced by uniform random ones (wrong predictions).

Figure: median ms per object of ``fit_similarity`` at 30 % wrong NOCS (also 0 % and 50 %).
Baseline: one plain ``umeyama`` on the same 2000 points, measured in the same run. For context
only, the same solve by ``umeyama_batch`` on a stack of one, i.e. in the textbook row-major
(N, 3) layout that ``umeyama`` avoids (its (3, N) layout is about 3x faster); MEASURED.md's
0.23 ms plain Umeyama is of that textbook kind.
Also the 2019 fitter's time, and both fitters' accuracy at 20 % wrong NOCS (the case
NOCS_FORMAT.md quotes) and with noisy NOCS values (sigma 0.02, plus 30 % wrong).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from benchmarks import goal, median_seconds
from nocs_studio.geometry.similarity import SimilarityFit, fit_similarity, umeyama, umeyama_batch
from nocs_studio.geometry.similarity_nocs2019 import fit_similarity_nocs2019
from nocs_studio.geometry.transforms import random_rotation, rotation_angle_deg

GOAL = {"ms": 2.0, "ratio": 8.0}


@dataclass(frozen=True)
class FitProblem:
    """Correspondences generated from a known similarity, with the truth to score against.

    Attributes:
        nocs: (N, 3) NOCS values, some replaced by random ones.
        points: (N, 3) camera points in metres (noisy depth).
        rotation: (3, 3) true rotation.
        translation: (3,) true translation, metres.
        scale: true metres per NOCS unit.
        extents: (3,) true NOCS box extents (norm 1).
        outliers: (N,) bool, the correspondences whose NOCS value was replaced.
    """

    nocs: np.ndarray
    points: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    extents: np.ndarray
    outliers: np.ndarray


def make_box_problem(
    rng: np.random.Generator,
    *,
    n_points: int = 2000,
    outlier_ratio: float = 0.3,
    depth_noise_m: float = 0.0015,
    visible_only: bool = True,
    scale_range_m: tuple[float, float] = (0.1, 0.3),
    nocs_step: float = 0.0,
    nocs_noise: float = 0.0,
) -> FitProblem:
    """A box object seen by a camera at the origin, as NOCS / depth correspondences.

    Args:
        rng: the random generator (the problem is a function of its state).
        n_points: correspondences to draw, area-uniform on the box surface.
        outlier_ratio: fraction of NOCS values replaced by uniform values in [0, 1]^3.
        depth_noise_m: standard deviation of the depth noise, applied along each pixel's ray.
        visible_only: sample only the faces facing the camera (else the whole surface).
        scale_range_m: range of the box diagonal (metres per NOCS unit).
        nocs_step: quantise NOCS values to this step (1/255 for 8-bit coord maps); 0 keeps them.
        nocs_noise: standard deviation of Gaussian noise on every NOCS value (a network's small
            errors), clipped to [0, 1].
    """
    extents = rng.uniform(0.3, 1.0, 3)
    extents /= np.linalg.norm(extents)
    scale = float(rng.uniform(*scale_range_m))
    rotation = random_rotation(rng)
    depth = rng.uniform(0.5, 1.0)
    translation = np.array([rng.uniform(-0.15, 0.15) * depth, rng.uniform(-0.15, 0.15) * depth, depth])

    # Six faces: axis a, side +-1; a face is seen when its outward normal points at the camera.
    faces = [(axis, side) for axis in range(3) for side in (-1.0, 1.0)]
    normals_cam = np.array([side * rotation[:, axis] for axis, side in faces])
    centres_cam = translation + scale * np.array([side * extents[a] / 2 * rotation[:, a] for a, side in faces])
    seen = np.einsum("fi,fi->f", normals_cam, centres_cam) < 0 if visible_only else np.ones(6, bool)
    areas = np.array([np.prod(np.delete(extents, axis)) for axis, _ in faces]) * seen
    face = rng.choice(6, size=n_points, p=areas / areas.sum())
    local = (rng.random((n_points, 3)) - 0.5) * extents
    for f, (axis, side) in enumerate(faces):
        local[face == f, axis] = side * extents[axis] / 2
    nocs = local + 0.5
    points = scale * local @ rotation.T + translation
    points *= 1.0 + rng.normal(0.0, depth_noise_m, n_points)[:, None] / points[:, 2:3]

    if nocs_noise > 0:
        nocs = np.clip(nocs + rng.normal(0.0, nocs_noise, nocs.shape), 0.0, 1.0)
    outliers = np.zeros(n_points, bool)
    outliers[rng.choice(n_points, size=int(round(outlier_ratio * n_points)), replace=False)] = True
    nocs[outliers] = rng.random((int(outliers.sum()), 3))
    if nocs_step > 0:
        nocs = np.clip(np.round(nocs / nocs_step) * nocs_step, 0.0, 1.0)
    return FitProblem(nocs, points, rotation, translation, scale, extents, outliers)


def fit_errors(fit: SimilarityFit, problem: FitProblem) -> tuple[float, float, float]:
    """(rotation error deg, translation error mm, signed scale error %) of a fit."""
    return (
        float(rotation_angle_deg(fit.rotation, problem.rotation)),
        float(np.linalg.norm(fit.translation - problem.translation) * 1000.0),
        float((fit.scale / problem.scale - 1.0) * 100.0),
    )


def _median_ms_per_object(fn, problems: list[FitProblem], *, repeat: int) -> float:
    cycle = itertools.cycle(problems)
    return median_seconds(lambda: fn(next(cycle)), repeat=repeat) * 1000.0


def _accuracy(fitter, problems: list[FitProblem]) -> dict:
    errors = np.array([fit_errors(fitter(p), p) for p in problems])
    return {
        "rot_deg": round(float(np.median(errors[:, 0])), 3),
        "trans_mm": round(float(np.median(errors[:, 1])), 3),
        "scale_pct": round(float(np.median(errors[:, 2])), 3),
        "worst_rot_deg": round(float(errors[:, 0].max()), 3),
        "worst_trans_mm": round(float(errors[:, 1].max()), 3),
        "worst_abs_scale_pct": round(float(np.abs(errors[:, 2]).max()), 3),
    }


def run(*, quick: bool) -> dict:
    """Time and score the fitters; JSON-ready (see the module docstring)."""
    rng = np.random.default_rng(2024)
    n_problems = 8 if quick else 40
    repeat = 40 if quick else 400
    by_ratio = {
        ratio: [make_box_problem(rng, outlier_ratio=ratio) for _ in range(n_problems)]
        for ratio in (0.0, 0.2, 0.3, 0.5)
    }
    noisy_nocs = [make_box_problem(rng, outlier_ratio=0.3, nocs_noise=0.02) for _ in range(n_problems)]

    def ours(p: FitProblem) -> SimilarityFit:
        return fit_similarity(p.nocs, p.points, rng=0)

    def nocs2019(p: FitProblem) -> SimilarityFit:
        return fit_similarity_nocs2019(p.nocs, p.points, rng=0)

    def plain(p: FitProblem):
        return umeyama(p.nocs - 0.5, p.points)

    def plain_row_major(p: FitProblem):
        return umeyama_batch((p.nocs - 0.5)[None], p.points[None])

    # Figure and baseline are measured twice, interleaved, keeping each one's better median, so
    # that load from other processes on the shared machine hits both alike.
    figure_runs, baseline_runs = [], []
    for _ in range(2):
        figure_runs.append(_median_ms_per_object(ours, by_ratio[0.3], repeat=repeat))
        baseline_runs.append(_median_ms_per_object(plain, by_ratio[0.3], repeat=repeat))
    figure, baseline = min(figure_runs), min(baseline_runs)
    ms = {
        "0pct_outliers": _median_ms_per_object(ours, by_ratio[0.0], repeat=repeat),
        "30pct_outliers": figure,
        "50pct_outliers": _median_ms_per_object(ours, by_ratio[0.5], repeat=repeat),
    }
    row_major_ms = _median_ms_per_object(plain_row_major, by_ratio[0.3], repeat=repeat)
    nocs2019_ms = _median_ms_per_object(nocs2019, by_ratio[0.2], repeat=max(10, repeat // 20))
    hypotheses = {
        f"{int(r * 100)}pct_outliers": float(np.median([ours(p).iterations for p in by_ratio[r]]))
        for r in (0.0, 0.3, 0.5)
    }
    return {
        "figure": {
            "ms_per_object": round(figure, 4),
            "what": "fit_similarity, 2000 points, 30% wrong NOCS, 1.5 mm depth noise",
        },
        "baseline": {"ms": round(baseline, 4), "what": "one plain umeyama() on the same 2000 points"},
        "ratio": round(figure / baseline, 2),
        "goals": [goal("fit_similarity per object (30% wrong NOCS)", figure, at_most=GOAL["ms"], unit="ms"),
                  goal("fit_similarity / one plain umeyama", figure / baseline, at_most=GOAL["ratio"], unit="x")],
        "ms_per_object": {k: round(v, 4) for k, v in ms.items()},
        "hypotheses_median": hypotheses,
        "context_row_major_umeyama_ms": round(row_major_ms, 4),
        "nocs2019_ms_per_object": round(nocs2019_ms, 3),
        "speedup_vs_nocs2019": round(nocs2019_ms / figure, 1),
        "accuracy_20pct_outliers": {
            "ours": _accuracy(ours, by_ratio[0.2]),
            "nocs2019": _accuracy(nocs2019, by_ratio[0.2]),
        },
        "accuracy_30pct_outliers_nocs_noise_0.02": {
            "ours": _accuracy(ours, noisy_nocs),
            "nocs2019": _accuracy(nocs2019, noisy_nocs),
        },
        "accuracy_ours": {
            f"{int(r * 100)}pct_outliers": _accuracy(ours, by_ratio[r]) for r in (0.0, 0.3, 0.5)
        },
        "problems_per_setting": n_problems,
        "repeat": repeat,
    }
