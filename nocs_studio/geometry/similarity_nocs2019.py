"""The 2019 NOCS pose fitter, rebuilt from its description as the baseline that ``fit_similarity`` beats.

Written from the description in NOCS_FORMAT.md ("The 2019 pose fitting, in words"), not from the
public code: source = NOCS - 0.5, target = depth points in millimetres; 100 hypotheses, each a
5-point Umeyama on indices drawn with replacement, solved and scored one at a time in a Python
loop as the original does; the inlier threshold is the ratio of the two sets' mean point norms.
That ratio is millimetres per NOCS unit of the *uncentred* camera points (metres-scale), so almost
every point is an inlier and the result equals a plain Umeyama on all points, outliers included.
The box size is ``2 * max|NOCS - 0.5|`` over all points. Use it for comparisons only.
"""

from __future__ import annotations

import numpy as np

from .similarity import (
    _MIN_DEPTH_SPREAD_M,
    _MIN_NOCS_SPREAD,
    FitError,
    SimilarityFit,
    _as_generator,
    _check_spread,
    _solve_stack,
    _validated_inputs,
)

NOCS2019_ITERATIONS = 100
NOCS2019_SAMPLE_SIZE = 5


def fit_similarity_nocs2019(
    nocs: np.ndarray, points: np.ndarray, *, rng: np.random.Generator | int | None = None
) -> SimilarityFit:
    """Fit ``points ~ s R (nocs - 0.5) + t`` the way the 2019 NOCS code does (see module docstring).

    Args:
        nocs: (N, 3) NOCS coordinates in [0, 1].
        points: (N, 3) camera-frame points in metres.
        rng: a ``np.random.Generator``, a seed, or None for the fixed default seed.

    Returns:
        A ``SimilarityFit`` in metres, like ``fit_similarity``'s.

    Raises:
        FitError: on invalid input (same checks as ``fit_similarity``) or if no hypothesis
            gives a finite model.
    """
    nocs, points, _ = _validated_inputs(nocs, points, None)
    gen = _as_generator(rng)
    source = nocs - 0.5
    _check_spread(source, "nocs values", _MIN_NOCS_SPREAD)  # the original does not check; we refuse
    _check_spread(points, "depth points", _MIN_DEPTH_SPREAD_M)  # rather than return a garbage pose
    target_mm = points * 1000.0
    threshold = np.mean(np.linalg.norm(target_mm, axis=1)) / np.mean(np.linalg.norm(source, axis=1))
    n = source.shape[0]

    best_inliers = None
    best_key = (-1, np.inf)
    for _ in range(NOCS2019_ITERATIONS):
        pick = gen.integers(0, n, NOCS2019_SAMPLE_SIZE)
        rotation, translation, scale = _solve_stack(source[pick], target_mm[pick], None)
        if not scale > 0:
            continue  # coincident sample
        residual = np.linalg.norm(scale * source @ rotation.T + translation - target_mm, axis=1)
        inliers = residual < threshold
        count = int(inliers.sum())
        key = (count, -float(residual[inliers].mean()) if count else -np.inf)
        if key > best_key:  # most inliers, then the smallest mean inlier residual
            best_key, best_inliers = key, inliers
    if best_inliers is None or best_key[0] < 3:
        raise FitError("no 2019-style hypothesis gave a finite model")

    rotation, translation, scale = _solve_stack(source[best_inliers], target_mm[best_inliers], None)
    inlier_residual = scale * source[best_inliers] @ rotation.T + translation - target_mm[best_inliers]
    residual = np.linalg.norm(inlier_residual, axis=1)
    return SimilarityFit(
        rotation=rotation,
        translation=translation / 1000.0,
        scale=float(scale) / 1000.0,
        extents=2.0 * np.abs(source).max(axis=0),
        inliers=best_inliers,
        inlier_ratio=float(best_inliers.mean()),
        rms_residual_m=float(np.sqrt(np.mean(residual**2))) / 1000.0,
        iterations=NOCS2019_ITERATIONS,
        threshold_m=float(threshold) / 1000.0,
    )
