"""Similarity fitting: Umeyama and the RANSAC fitter against poses the data was generated with."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.fit import FitProblem, fit_errors, make_box_problem
from nocs_studio.geometry import (
    FitError,
    ObjectPose,
    fit_similarity,
    fit_similarity_nocs2019,
    random_rotation,
    rotation_angle_deg,
    transform_points,
    umeyama,
    umeyama_batch,
)
from nocs_studio.geometry.similarity import DEFAULT_SEED


def _similar(rng: np.random.Generator, src: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    rotation = random_rotation(rng)
    translation = rng.uniform(-1, 1, 3)
    scale = float(rng.uniform(0.1, 3.0))
    return rotation, translation, scale, scale * src @ rotation.T + translation


def _problems(seed: int, count: int, **options) -> list[FitProblem]:
    rng = np.random.default_rng(seed)
    return [make_box_problem(rng, **options) for _ in range(count)]


# ---------------------------------------------------------------- umeyama


def test_umeyama_is_exact_on_noiseless_points():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3))
    rotation, translation, scale, dst = _similar(rng, src)
    r, t, s = umeyama(src, dst)
    np.testing.assert_allclose(r, rotation, atol=1e-12)
    np.testing.assert_allclose(t, translation, atol=1e-12)
    assert s == pytest.approx(scale, rel=1e-12)


def test_umeyama_planar_points_get_a_rotation_where_plain_svd_reflects():
    # Coplanar points make the cross-covariance rank 2: U V^T is then a reflection for about half
    # of the poses. Pick one where it is, so the test proves the correction.
    src = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [1, 1, 0], [-1, 0.5, 0]], dtype=float)
    src -= src.mean(axis=0)
    for seed in range(50):
        rotation, translation, scale, dst = _similar(np.random.default_rng(seed), src)
        u, _, vt = np.linalg.svd((dst - dst.mean(axis=0)).T @ src)
        if np.linalg.det(u @ vt) < 0:
            break
    else:
        pytest.fail("no reflection-prone pose found")
    r, t, s = umeyama(src, dst)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(r, rotation, atol=1e-10)
    np.testing.assert_allclose(t, translation, atol=1e-10)
    assert s == pytest.approx(scale, rel=1e-10)


def test_umeyama_of_a_mirror_image_is_still_a_proper_rotation():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(30, 3))
    mirrored = src * np.array([1.0, 1.0, -1.0])
    r, _, s = umeyama(src, mirrored)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert s > 0


def test_umeyama_ignores_zero_weights_and_counts_integer_weights_as_copies():
    rng = np.random.default_rng(2)
    src = rng.normal(size=(15, 3))
    rotation, translation, scale, dst = _similar(rng, src)
    garbage_src, garbage_dst = rng.normal(size=(10, 3)), rng.normal(size=(10, 3))
    weights = np.r_[np.ones(15), np.zeros(10)]
    r, t, s = umeyama(np.r_[src, garbage_src], np.r_[dst, garbage_dst], weights)
    np.testing.assert_allclose(r, rotation, atol=1e-12)
    np.testing.assert_allclose(t, translation, atol=1e-12)
    assert s == pytest.approx(scale, rel=1e-12)

    noisy = dst + rng.normal(0, 0.05, dst.shape)
    counts = rng.integers(1, 4, 15)
    weighted = umeyama(src, noisy, counts.astype(float))
    copied = umeyama(np.repeat(src, counts, axis=0), np.repeat(noisy, counts, axis=0))
    for a, b in zip(weighted, copied):
        np.testing.assert_allclose(a, b, atol=1e-12)
    unweighted = umeyama(src, noisy)
    assert not np.allclose(weighted[0], unweighted[0], atol=1e-6)  # the weights did change the fit


def test_umeyama_batch_matches_one_at_a_time():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(6, 5, 3))
    dst = rng.normal(size=(6, 5, 3))
    weights = rng.uniform(0.1, 1.0, (6, 5))
    for w in (None, weights):
        rotations, translations, scales = umeyama_batch(src, dst, w)
        for i in range(6):
            r, t, s = umeyama(src[i], dst[i], None if w is None else w[i])
            np.testing.assert_allclose(rotations[i], r, atol=1e-12)
            np.testing.assert_allclose(translations[i], t, atol=1e-12)
            assert scales[i] == pytest.approx(s, rel=1e-12)
    assert np.all(np.linalg.det(rotations) > 0)


def test_umeyama_batch_marks_coincident_samples_instead_of_failing():
    src = np.zeros((2, 3, 3))
    src[1] = np.eye(3)
    _, _, scales = umeyama_batch(src, np.ones((2, 3, 3)) + np.eye(3))
    assert scales[0] == 0.0 and scales[1] == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("src", "dst", "weights", "reason"),
    [
        (np.ones((5, 3)), np.eye(5, 3), None, "source points coincide"),
        (np.outer(np.arange(5.0), [1, 2, 3]), np.eye(5, 3), None, "collinear"),
        (np.eye(5, 3), np.ones((5, 3)), None, "target points coincide"),
        (np.eye(5, 3), np.eye(4, 3), None, "must both be"),
        (np.eye(5, 3) * np.nan, np.eye(5, 3), None, "NaN"),
        (np.eye(5, 3), np.eye(5, 3), -np.ones(5), ">= 0"),
        (np.eye(5, 3), np.eye(5, 3), np.zeros(5), "sum to zero"),
    ],
)
def test_umeyama_rejects_what_cannot_fix_a_similarity(src, dst, weights, reason):
    with pytest.raises(FitError, match=reason):
        umeyama(src, dst, weights)


# ---------------------------------------------------------------- fit_similarity: accuracy


def _assert_accurate(fit, problem: FitProblem, *, deg: float, mm: float, pct: float) -> None:
    rot, trans, scale = fit_errors(fit, problem)
    assert rot <= deg and trans <= mm and abs(scale) <= pct, (rot, trans, scale)


@pytest.mark.parametrize(
    ("outlier_ratio", "deg", "mm", "pct"),
    [(0.3, 0.5, 2.0, 1.0), (0.5, 1.0, 5.0, 2.0)],
)
def test_fit_recovers_the_pose_through_wrong_nocs_values(outlier_ratio, deg, mm, pct):
    for problem in _problems(10, 4, outlier_ratio=outlier_ratio, depth_noise_m=0.0015):
        fit = fit_similarity(problem.nocs, problem.points, rng=0)
        _assert_accurate(fit, problem, deg=deg, mm=mm, pct=pct)
        true_inliers = ~problem.outliers
        assert np.mean(fit.inliers[true_inliers]) >= 0.99  # keeps the good correspondences
        assert np.mean(fit.inliers[problem.outliers]) <= 0.025  # and drops the wrong ones
        assert fit.inlier_ratio == pytest.approx(fit.inliers.mean())
        # The 1.5 mm depth noise, plus the odd wrong value that lands within the threshold.
        assert 0.0012 <= fit.rms_residual_m <= 0.0035


def test_fit_handles_8_bit_coord_maps_and_small_objects():
    for problem in _problems(11, 3, outlier_ratio=0.3, nocs_step=1 / 255, scale_range_m=(0.1, 0.12)):
        _assert_accurate(fit_similarity(problem.nocs, problem.points), problem, deg=0.5, mm=2.0, pct=1.0)


@pytest.mark.parametrize("visible_only", [False, True])
def test_fit_recovers_box_extents(visible_only):
    # Centred percentiles recover the full box even from the half the camera sees.
    for problem in _problems(12, 3, outlier_ratio=0.3, visible_only=visible_only):
        fit = fit_similarity(problem.nocs, problem.points)
        np.testing.assert_allclose(fit.extents, problem.extents, rtol=0.05)
        np.testing.assert_allclose(fit.size_m, problem.scale * problem.extents, rtol=0.05)


def test_pose_maps_nocs_onto_the_depth_points():
    problem = _problems(13, 1, outlier_ratio=0.3, depth_noise_m=0.0)[0]
    # Noiseless: a micrometre threshold admits exactly the true correspondences.
    fit = fit_similarity(problem.nocs, problem.points, inlier_threshold_m=1e-6)
    np.testing.assert_array_equal(fit.inliers, ~problem.outliers)
    pose = fit.pose(6, handle_visible=False)
    assert isinstance(pose, ObjectPose) and pose.class_id == 6 and not pose.handle_visible
    mapped = transform_points(pose.rt, problem.nocs - 0.5)
    np.testing.assert_allclose(mapped[fit.inliers], problem.points[fit.inliers], atol=1e-9)
    assert fit.rms_residual_m < 1e-9
    np.testing.assert_allclose(pose.rotation, problem.rotation, atol=1e-9)
    assert pose.scale == pytest.approx(problem.scale, rel=1e-9)


def test_threshold_is_relative_to_the_object_size_unless_given_in_metres():
    problem = _problems(14, 1, outlier_ratio=0.3)[0]
    centre = problem.points.mean(axis=0)
    small = fit_similarity(problem.nocs, problem.points, rng=0)
    doubled = fit_similarity(problem.nocs, 2.0 * (problem.points - centre) + centre, rng=0)
    assert doubled.threshold_m == pytest.approx(2.0 * small.threshold_m)
    assert doubled.scale == pytest.approx(2.0 * small.scale, rel=1e-6)
    # 0.1 x the 5-95 % box diagonal of the depth points (camera axes): about 0.1 x the object's size.
    assert 0.3 * 0.1 * problem.scale < small.threshold_m < 0.2 * problem.scale
    fixed = fit_similarity(problem.nocs, problem.points, inlier_threshold_m=0.004)
    assert fixed.threshold_m == 0.004
    _assert_accurate(fixed, problem, deg=0.5, mm=2.0, pct=1.0)


def test_fit_honours_weights():
    rng = np.random.default_rng(15)
    problem = make_box_problem(rng, outlier_ratio=0.2)
    # Corrupt 60 % more of the correspondences but give them weight 0: 80 % wrong in all, yet
    # the positive-weight points hold only 20 % outliers.
    corrupted = rng.random(problem.nocs.shape[0]) < 0.6
    nocs = problem.nocs.copy()
    nocs[corrupted] = rng.random((int(corrupted.sum()), 3))
    weights = np.where(corrupted, 0.0, 1.0)
    fit = fit_similarity(nocs, problem.points, weights=weights, rng=0)
    _assert_accurate(fit, problem, deg=0.5, mm=2.0, pct=1.0)
    assert not fit.inliers[corrupted].any()
    assert fit.inlier_ratio == pytest.approx(fit.inliers.sum() / (~corrupted).sum())
    assert fit.iterations < 100  # sampled from the 20 %-outlier pool, not the 80 % one


def test_final_model_is_the_weighted_least_squares_fit_of_the_reported_inliers():
    problem = _problems(22, 1, outlier_ratio=0.3)[0]
    weights = np.random.default_rng(22).uniform(0.2, 1.0, problem.nocs.shape[0])
    fit = fit_similarity(problem.nocs, problem.points, weights=weights)
    inl = fit.inliers
    r, t, s = umeyama(problem.nocs[inl] - 0.5, problem.points[inl], weights[inl])
    np.testing.assert_allclose(fit.rotation, r, atol=1e-12)
    np.testing.assert_allclose(fit.translation, t, atol=1e-12)
    assert fit.scale == pytest.approx(s, rel=1e-12)
    unweighted = umeyama(problem.nocs[inl] - 0.5, problem.points[inl])
    assert not np.allclose(fit.translation, unweighted[1], atol=1e-8)
    residual = np.linalg.norm(s * (problem.nocs - 0.5) @ r.T + t - problem.points, axis=1)
    assert fit.rms_residual_m == pytest.approx(np.sqrt(np.mean(residual[inl] ** 2)))
    assert np.all(residual[inl] <= fit.threshold_m)


def test_adaptive_stopping_draws_more_hypotheses_for_more_outliers():
    clean = _problems(16, 1, outlier_ratio=0.0)[0]
    dirty = _problems(16, 1, outlier_ratio=0.7)[0]
    easy = fit_similarity(clean.nocs, clean.points, batch_size=20)
    hard = fit_similarity(dirty.nocs, dirty.points, batch_size=20)
    assert easy.iterations == 20  # the first batch already gives the confidence
    assert hard.iterations > 5 * easy.iterations
    medium = _problems(16, 1, outlier_ratio=0.3)[0]
    # At 30 % outliers a 1e-6 failure chance needs ~33 hypotheses: the cap of 25 stops it first.
    capped = fit_similarity(medium.nocs, medium.points, batch_size=8, confidence=1 - 1e-6, max_iterations=25)
    assert capped.iterations == 25


def test_inverse_scale_is_unbiased_under_nocs_noise_where_umeyamas_shrinks():
    # A network's NOCS values are noisy: least squares in the depth space treats them as exact and
    # shrinks the scale by var(true) / var(noisy); the inverse fit's scale does not.
    umeyama_errors, inverse_errors = [], []
    for problem in _problems(30, 6, outlier_ratio=0.2, nocs_noise=0.03):
        plain = fit_similarity(problem.nocs, problem.points, rng=0)
        inverse = fit_similarity(problem.nocs, problem.points, rng=0, scale_estimate="inverse")
        np.testing.assert_array_equal(inverse.rotation, plain.rotation)  # same inliers, same rotation
        umeyama_errors.append(fit_errors(plain, problem)[2])
        inverse_errors.append(fit_errors(inverse, problem)[2])
    assert np.mean(umeyama_errors) < -1.5  # percent
    assert abs(np.mean(inverse_errors)) < 0.5
    clean = _problems(31, 1, outlier_ratio=0.2)[0]  # and exact NOCS values give the true scale either way
    _assert_accurate(fit_similarity(clean.nocs, clean.points, scale_estimate="inverse"), clean, deg=0.5, mm=2.0, pct=1.0)


def test_depth_extents_measure_the_size_where_nocs_values_fall_short_of_the_silhouette():
    # A network's NOCS values stop short of the object's extremes (here: the outer fifth of every
    # half-axis clipped): the NOCS extents come out small, the depth points' extents do not.
    rng = np.random.default_rng(40)
    nocs_errors, depth_errors = [], []
    for _ in range(8):
        problem = make_box_problem(rng, outlier_ratio=0.2, nocs_noise=0.02)
        half = problem.extents / 2
        pulled = problem.nocs.copy()
        inside = ~problem.outliers
        pulled[inside] = 0.5 + np.clip(problem.nocs[inside] - 0.5, -0.8 * half, 0.8 * half)
        size = problem.scale * problem.extents
        for source, errors in (("nocs", nocs_errors), ("depth", depth_errors)):
            fit = fit_similarity(pulled, problem.points, rng=0, scale_estimate="inverse", extents_from=source, extent_percentile=99.0)
            errors.extend(fit.scale * fit.extents / size - 1.0)
    assert np.median(nocs_errors) < -0.05
    assert abs(np.median(depth_errors)) < 0.01 and np.max(np.abs(depth_errors)) < 0.06
    clean = _problems(41, 1, outlier_ratio=0.2, depth_noise_m=0.0)[0]  # exact data: both give the true box
    for source in ("nocs", "depth"):
        fit = fit_similarity(clean.nocs, clean.points, rng=0, extents_from=source, extent_percentile=100.0)
        np.testing.assert_allclose(fit.scale * fit.extents, clean.scale * clean.extents, rtol=0.01)
    with pytest.raises(ValueError, match="extents_from"):
        fit_similarity(clean.nocs, clean.points, extents_from="mesh")


def test_large_objects_refit_on_a_draw_and_classify_every_point():
    problem = make_box_problem(np.random.default_rng(32), n_points=20000, outlier_ratio=0.3)
    fit = fit_similarity(problem.nocs, problem.points, rng=0, refit_points=2000)
    every = fit_similarity(problem.nocs, problem.points, rng=0, refit_points=10**6)
    _assert_accurate(fit, problem, deg=0.5, mm=2.0, pct=1.0)
    assert fit.inliers.shape == (20000,)
    assert np.mean(fit.inliers[~problem.outliers]) >= 0.99 and np.mean(fit.inliers[problem.outliers]) <= 0.025
    assert fit.inlier_ratio == pytest.approx(fit.inliers.mean())
    assert rotation_angle_deg(fit.rotation, every.rotation) < 0.1
    assert fit.scale == pytest.approx(every.scale, rel=2e-3)


def test_fit_is_deterministic_for_a_seed():
    problem = _problems(17, 1, outlier_ratio=0.5)[0]
    first = fit_similarity(problem.nocs, problem.points, rng=5)
    again = fit_similarity(problem.nocs, problem.points, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(first.rotation, again.rotation)
    np.testing.assert_array_equal(first.inliers, again.inliers)
    assert (first.scale, first.iterations) == (again.scale, again.iterations)
    default = fit_similarity(problem.nocs, problem.points)
    seeded = fit_similarity(problem.nocs, problem.points, rng=DEFAULT_SEED)
    np.testing.assert_array_equal(default.translation, seeded.translation)


# ---------------------------------------------------------------- fit_similarity: bad input


def _good_pair(n: int = 50) -> tuple[np.ndarray, np.ndarray]:
    problem = _problems(18, 1, n_points=n, outlier_ratio=0.0)[0]
    return problem.nocs, problem.points


def _line(n: int = 50) -> np.ndarray:
    return np.outer(np.linspace(0.1, 0.9, n), [1.0, 0.5, 0.25])


def _degenerate_cases():
    nocs, points = _good_pair()
    on_line = _line() + [0.0, 0.0, 0.5]
    cases = {
        "fewer than 4": (nocs[:3], points[:3], "at least 4"),
        "shape mismatch": (nocs, points[:-1], "must match"),
        "not (N, 3)": (nocs[:, :2], points[:, :2], r"\(N, 3\)"),
        "nan nocs": (np.where(np.arange(50)[:, None] == 7, np.nan, nocs), points, "nocs holds NaN"),
        "inf points": (nocs, np.where(np.arange(50)[:, None] == 7, np.inf, points), "points hold NaN"),
        "zero depth": (nocs, points * [1, 1, 0], "z <= 0"),
        "negative depth": (nocs, points * [1, 1, -1], "z <= 0"),
        "nocs out of range": (nocs * 1.2, points, r"\[0, 1\]"),
        "coincident nocs": (np.full_like(nocs, 0.3), points, "nocs values coincide"),
        "collinear nocs": (_line(), points, "nocs values are .near-.collinear"),
        "coincident depth": (nocs, np.tile(points[:1], (50, 1)), "depth points coincide"),
        "collinear depth": (nocs, on_line, "depth points are .near-.collinear"),
        "nearly collinear nocs": (_line() + np.random.default_rng(0).normal(0, 1e-4, (50, 3)), points,
                                  "nocs values are .near-.collinear"),
    }
    return [pytest.param(*case, id=name) for name, case in cases.items()]


@pytest.mark.parametrize(("nocs", "points", "reason"), _degenerate_cases())
def test_fit_rejects_degenerate_input_with_the_reason(nocs, points, reason):
    with pytest.raises(FitError, match=reason):
        fit_similarity(nocs, points)


def test_fit_accepts_nocs_rounding_just_outside_the_unit_cube():
    nocs, points = _good_pair()
    nocs = nocs.copy()
    nocs[0, 0], nocs[1, 1] = -1e-6, 1 + 1e-6
    fit_similarity(nocs, points)


def test_fit_refuses_nocs_that_do_not_match_the_depth():
    rng = np.random.default_rng(19)
    problem = make_box_problem(rng, outlier_ratio=0.0)
    unrelated = rng.random(problem.nocs.shape)
    with pytest.raises(FitError, match="agree with any hypothesis"):
        fit_similarity(unrelated, problem.points)


@pytest.mark.parametrize(
    ("weights", "reason"),
    [
        (np.ones(49), "weights must have shape"),
        (-np.ones(50), ">= 0"),
        (np.r_[np.ones(3), np.zeros(47)], "positive weight"),
    ],
)
def test_fit_rejects_bad_weights(weights, reason):
    nocs, points = _good_pair()
    with pytest.raises(FitError, match=reason):
        fit_similarity(nocs, points, weights=weights)


# ---------------------------------------------------------------- the 2019 baseline


def test_nocs2019_fitter_is_plain_umeyama_on_every_point():
    problem = _problems(20, 1, outlier_ratio=0.2)[0]
    old = fit_similarity_nocs2019(problem.nocs, problem.points)
    assert old.inliers.all()  # the metres-scale threshold lets every point in
    r, t, s = umeyama(problem.nocs - 0.5, problem.points)
    np.testing.assert_allclose(old.rotation, r, atol=1e-9)
    np.testing.assert_allclose(old.translation, t, atol=1e-9)
    assert old.scale == pytest.approx(s, rel=1e-9)
    np.testing.assert_allclose(old.extents, 2 * np.abs(problem.nocs - 0.5).max(axis=0))
    # ... which is what wrong NOCS values ruin: the scale collapses, ours does not.
    rot, _, scale_pct = fit_errors(old, problem)
    assert scale_pct < -20 and rot > 0.5
    _assert_accurate(fit_similarity(problem.nocs, problem.points), problem, deg=0.5, mm=2.0, pct=1.0)


def test_nocs2019_fitter_is_exact_without_outliers():
    problem = _problems(21, 1, outlier_ratio=0.0, depth_noise_m=0.0)[0]
    old = fit_similarity_nocs2019(problem.nocs, problem.points)
    assert rotation_angle_deg(old.rotation, problem.rotation) < 1e-6
    assert old.scale == pytest.approx(problem.scale, rel=1e-9)
