"""Similarity fitting: NOCS coordinates + depth points -> metric 6D pose and size.

A NOCS point p maps to the camera point ``s R (p - 0.5) + t``. ``umeyama`` solves that least-squares
problem in closed form (Umeyama 1991); ``fit_similarity`` wraps it in a RANSAC that survives the
wrong NOCS values a network predicts (typically 20-50 % of a mask).

Why hand-written: no library offers a weighted similarity RANSAC that fits a sub-millisecond
budget. open3d's ``registration_ransac_based_on_correspondence`` (with scaling) has no per-point
weights, takes an absolute threshold, draws from a global seed and needs point-cloud conversions
per call; scikit-image's ``ransac`` makes Python calls per hypothesis. Here a batch of minimal
samples is solved with one stacked SVD and scored with one matrix product.

The RANSAC, in order:

1. Validate shapes, finite values, positive depth and NOCS in [0, 1].
2. Inlier threshold relative to the object's size, taken from the data rather than from a
   hypothesis (so that a wrong hypothesis cannot inflate its own threshold): ``inlier_threshold``
   times the diagonal of the 5-95 percentile box of the depth points (on a random subset). The
   depth points are all (nearly) on the object, so their spread is a robust size even when half
   the NOCS values are wrong, and the percentiles ignore a few background pixels. The default 0.1
   (0.07-0.12 NOCS units, depending on the view) keeps the inliers of a network's noisy NOCS,
   while a random wrong value lands inside it with probability 0.1-0.7 % (a ball of that radius
   in the unit cube); those few stay in the inlier set.
3. Hypotheses in batches (the first small, each next one twice as large): 3-point samples solved
   by a stacked Umeyama, scored preemptively with a truncated-quadratic (MSAC) cost on a fixed
   random subset of the points. After each batch the number of hypotheses needed is updated with
   ``log(1 - confidence) / log(1 - w^k)`` from the best inlier ratio ``w`` seen on the subset.
4. Local optimisation (LO-RANSAC style): classify the points by the best hypothesis, refit on the
   inliers with the weighted Umeyama and re-classify, a few times, until the set stops changing.
   Objects close to the camera have tens of thousands of pixels, far more than a least-squares
   fit of 7 parameters needs, so these rounds use a random draw of about ``refit_points`` of them
   when there are more than twice as many; the final pose then classifies every point once, which
   gives the reported inliers.
5. Extents: ``2 * percentile(|nocs - 0.5|)`` over the inliers of the refit, per axis. Centred on
   0.5 because the NOCS box is centred there by construction, so the half of the object that the
   camera never sees is not needed; a percentile rather than the maximum so that a few stray
   inliers do not grow it. Or (``extents_from="depth"``) the same percentile of the inlier depth
   points carried into the object's frame by the final pose, ``|R^T (p - t)| / s``: the size the
   sensor measured along the object's axes. A network's NOCS values near the silhouette are
   pulled towards the object's middle (classification into bins regresses to the mean), so
   NOCS extents come out small, while the depth points are where the surface is.
6. Scale: Umeyama's least-squares scale of the last refit, or (``scale_estimate="inverse"``) that
   of the inverse fit, which noise on the NOCS values does not shrink (``_inverse_scale``).

Degenerate sets (coincident or (near-)collinear NOCS values or depth points) make every hypothesis
or the inliers' refit degenerate, so they cannot produce a fit; the precise reason is diagnosed
only on that failure path, which keeps the checks off the time of every good fit.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..runtime import one_blas_thread
from .pose import ObjectPose

DEFAULT_SEED = 0
"""Seed used when ``rng`` is None, so that a fit without a seed is still reproducible."""

NOCS_RANGE_TOLERANCE = 1e-4
"""How far outside [0, 1] a NOCS value may be (rounding) before the input is rejected."""

MIN_SPREAD_RATIO = 1e-2
"""A point set whose second principal spread (std) is below this fraction of the first is treated
as collinear: the rotation about the line would be set by noise alone."""

_MIN_NOCS_SPREAD = 1e-6
_MIN_DEPTH_SPREAD_M = 1e-6


class FitError(ValueError):
    """The correspondences cannot give a meaningful similarity; the message says why."""


@dataclass(frozen=True, eq=False)
class SimilarityFit:
    """Result of a similarity fit from NOCS coordinates to camera points.

    Attributes:
        rotation: (3, 3) proper rotation, NOCS frame to camera frame.
        translation: (3,) metres, the camera position of NOCS (0.5, 0.5, 0.5).
        scale: metres per NOCS unit (the object's bounding-box diagonal).
        extents: (3,) NOCS box extents from the inliers (robust percentile of ``|nocs - 0.5|``).
        inliers: (N,) bool, the correspondences the final refit used (after a refit on a draw of
            the points: all those within the threshold of the final pose).
        inlier_ratio: fraction of the correspondences (those with positive weight, if weighted)
            that are inliers.
        rms_residual_m: RMS 3D residual of the inliers after the final refit, metres.
        iterations: number of hypotheses evaluated.
        threshold_m: the inlier threshold used, metres.
    """

    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    extents: np.ndarray
    inliers: np.ndarray
    inlier_ratio: float
    rms_residual_m: float
    iterations: int
    threshold_m: float

    @property
    def size_m(self) -> np.ndarray:
        """Metric box size (3,): ``scale * extents``."""
        return self.scale * self.extents

    def pose(self, class_id: int, handle_visible: bool = True) -> ObjectPose:
        """The fit as an ``ObjectPose`` of class ``class_id``."""
        return ObjectPose(class_id, self.rotation, self.translation, self.scale, self.extents, handle_visible)


def _solve_stack(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Umeyama on stacks: ``src``, ``dst`` (..., k, 3), ``weights`` (..., k) or None.

    Returns rotation (..., 3, 3), translation (..., 3) and scale (...). No checks: coincident
    source or target points give scale 0, which callers treat as a failed hypothesis.
    """
    if weights is None:
        inv_n = 1.0 / src.shape[-2]
        mu_src = src.sum(axis=-2) * inv_n
        mu_dst = dst.sum(axis=-2) * inv_n
        src_c = src - mu_src[..., None, :]
        dst_c = dst - mu_dst[..., None, :]
        cov = (np.swapaxes(dst_c, -1, -2) @ src_c) * inv_n
        var_src = np.einsum("...ki,...ki->...", src_c, src_c) * inv_n
    else:
        w = weights / np.sum(weights, axis=-1, keepdims=True)
        mu_src = (w[..., None, :] @ src)[..., 0, :]
        mu_dst = (w[..., None, :] @ dst)[..., 0, :]
        src_c = src - mu_src[..., None, :]
        dst_c = dst - mu_dst[..., None, :]
        cov = np.swapaxes(dst_c * w[..., None], -1, -2) @ src_c
        var_src = np.einsum("...ki,...ki,...k->...", src_c, src_c, w)
    u, sv, vt = np.linalg.svd(cov)
    rotation = u @ vt
    # Reflection-safe (Umeyama's S): if U V^T is a reflection, flip the weakest singular direction.
    # This also covers rank-2 covariances (planar or 3-point sets), where det(cov) is 0.
    reflected = np.linalg.det(rotation) < 0
    sign = 1.0 - 2.0 * reflected
    if reflected.any():
        u[..., :, 2] *= sign[..., None]
        rotation = u @ vt
    # Coincident sources have cov = 0, so the trace is 0 and the clamped variance gives scale 0
    # (an invalid model) without a division warning.
    scale = (sv[..., 0] + sv[..., 1] + sign * sv[..., 2]) / np.maximum(var_src, 1e-300)
    translation = mu_dst - scale[..., None] * (rotation @ mu_src[..., :, None])[..., 0]
    return rotation, translation, scale


def _solve_columns(src_t: np.ndarray, dst_t: np.ndarray, w: np.ndarray | None):
    """Umeyama for (3, n) point columns (the layout of the refits); returns R, t, s, singular values."""
    if w is None:
        mu_src = src_t.mean(axis=1)
        mu_dst = dst_t.mean(axis=1)
        src_c = src_t - mu_src[:, None]
        dst_c = dst_t - mu_dst[:, None]
        inv_n = 1.0 / src_t.shape[1]
        cov = (dst_c @ src_c.T) * inv_n
        var_src = float(np.einsum("ij,ij->", src_c, src_c)) * inv_n
    else:
        w = w / w.sum()
        mu_src = src_t @ w
        mu_dst = dst_t @ w
        src_c = src_t - mu_src[:, None]
        dst_c = dst_t - mu_dst[:, None]
        cov = (dst_c * w) @ src_c.T
        var_src = float(np.einsum("ij,ij,j->", src_c, src_c, w))
    u, sv, vt = np.linalg.svd(cov)
    rotation = u @ vt
    (a, b, c), (d, e, f), (g, h, i) = rotation.tolist()
    sign = 1.0
    if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) < 0:  # reflection: see _solve_stack
        sign = -1.0
        u[:, 2] = -u[:, 2]
        rotation = u @ vt
    scale = (sv[0] + sv[1] + sign * sv[2]) / var_src if var_src > 0 else math.nan
    translation = mu_dst - scale * (rotation @ mu_src)
    return rotation, translation, scale, sv


def _as_correspondences(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None, *, batched: bool):
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    ndim = 3 if batched else 2
    if src.ndim != ndim or src.shape[-1] != 3 or src.shape != dst.shape:
        want = "(B, k, 3)" if batched else "(N, 3)"
        raise FitError(f"src and dst must both be {want}, got {src.shape} and {dst.shape}")
    if not (np.isfinite(src).all() and np.isfinite(dst).all()):
        raise FitError("src or dst holds NaN or inf")
    if weights is not None:
        weights = np.asarray(weights, dtype=np.float64)
        if weights.shape != src.shape[:-1]:
            raise FitError(f"weights must have shape {src.shape[:-1]}, got {weights.shape}")
        if not np.isfinite(weights).all() or (weights < 0).any():
            raise FitError("weights must be finite and >= 0")
        if not (weights.sum(axis=-1) > 0).all():
            raise FitError("weights sum to zero")
    return src, dst, weights


def umeyama(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, float]:
    """Weighted least-squares similarity ``dst ~ s R src + t`` (Umeyama 1991).

    Minimises ``sum_i w_i ||dst_i - (s R src_i + t)||^2`` over proper rotations R (never a
    reflection, also for planar point sets), scale s > 0 and translation t.

    Args:
        src: (N, 3) source points (e.g. NOCS - 0.5).
        dst: (N, 3) target points.
        weights: optional (N,) non-negative weights; a zero weight ignores the point.

    Returns:
        ``(rotation (3, 3), translation (3,), scale)``.

    Raises:
        FitError: on bad shapes, non-finite values, or points that cannot fix a similarity
            (coincident or collinear source, coincident target).
    """
    src, dst, weights = _as_correspondences(src, dst, weights, batched=False)
    if weights is not None:
        keep = weights > 0
        if not keep.all():
            src, dst, weights = src[keep], dst[keep], weights[keep]
    if src.shape[0] < 3:
        raise FitError(f"need at least 3 points with positive weight, got {src.shape[0]}")
    # (3, N) columns: the reductions and the covariance GEMM run on contiguous rows (3x faster).
    rotation, translation, scale, sv = _solve_columns(
        np.ascontiguousarray(src.T), np.ascontiguousarray(dst.T), weights
    )
    if not scale == scale:  # NaN: zero source variance
        raise FitError("source points coincide")
    if not sv[0] > 0:
        raise FitError("target points coincide")
    if sv[1] <= 1e-10 * sv[0]:
        raise FitError("points are collinear: the rotation about their line is undetermined")
    return rotation, translation, float(scale)


def umeyama_batch(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``umeyama`` for a stack of B problems at once (one stacked SVD, no Python loop).

    Args:
        src: (B, k, 3) source points.
        dst: (B, k, 3) target points.
        weights: optional (B, k) non-negative weights.

    Returns:
        ``(rotations (B, 3, 3), translations (B, 3), scales (B,))``. A problem whose source
        or target points coincide gets scale 0 (an invalid model) instead of an error, so that
        one degenerate sample does not stop a batch.
    """
    src, dst, weights = _as_correspondences(src, dst, weights, batched=True)
    return _solve_stack(src, dst, weights)


def _as_generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(DEFAULT_SEED if rng is None else rng)


def _validated_inputs(nocs, points, weights):
    nocs = np.asarray(nocs, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    if nocs.ndim != 2 or nocs.shape[1] != 3:
        raise FitError(f"nocs must be (N, 3), got shape {nocs.shape}")
    if points.shape != nocs.shape:
        raise FitError(f"points must match nocs {nocs.shape}, got shape {points.shape}")
    if nocs.shape[0] < 4:
        raise FitError(f"need at least 4 correspondences, got {nocs.shape[0]}")
    # min / max propagate NaN, so one pair of reductions per array screens everything; the exact
    # reason is worked out only when the screen fails.
    low, high = float(nocs.min()), float(nocs.max())
    if not (low >= -NOCS_RANGE_TOLERANCE and high <= 1 + NOCS_RANGE_TOLERANCE):
        if not np.isfinite(nocs).all():
            raise FitError("nocs holds NaN or inf")
        raise FitError(f"nocs values must lie in [0, 1], got range [{low:.4g}, {high:.4g}]")
    if not math.isfinite(float(points.sum())) and not np.isfinite(points).all():
        raise FitError("points hold NaN or inf")
    if not points[:, 2].min() > 0:
        raise FitError("points have zero or negative depth (z <= 0): "
                       "invalid depth pixels were not masked out")
    if weights is not None:
        weights = np.asarray(weights, dtype=np.float64)
        if weights.shape != (nocs.shape[0],):
            raise FitError(f"weights must have shape ({nocs.shape[0]},), got {weights.shape}")
        if not np.isfinite(weights).all() or weights.min() < 0:
            raise FitError("weights must be finite and >= 0")
    return nocs, points, weights


def _check_spread(points: np.ndarray, name: str, floor: float) -> None:
    """Raise unless the (n, 3) points span at least a plane (and more than ``floor`` along it)."""
    centred = points - points.mean(axis=0)
    lam0, lam1, lam2 = np.linalg.eigvalsh(centred.T @ centred / points.shape[0])  # ascending
    if not lam2 > floor * floor:
        raise FitError(f"all {name} coincide")
    if lam1 < (MIN_SPREAD_RATIO * MIN_SPREAD_RATIO) * lam2:
        raise FitError(f"{name} are (near-)collinear: the rotation about their line is undetermined")


def _raise_degenerate(src: np.ndarray, dst: np.ndarray, problem: str) -> None:
    """Raise the most specific ``FitError``: a degenerate input set if there is one, else ``problem``.

    Run only when the RANSAC fails, so that a good fit never pays for the diagnosis: a collinear or
    coincident set makes every hypothesis (and the inliers' refit) degenerate, so it cannot pass.
    """
    _check_spread(src, "nocs values", _MIN_NOCS_SPREAD)
    _check_spread(dst, "depth points", _MIN_DEPTH_SPREAD_M)
    raise FitError(problem)


def _robust_size_m(points_t: np.ndarray) -> float:
    """Diagonal of the 5-95 percentile box of (3, n) depth points (see the module docstring)."""
    n = points_t.shape[1]
    lo, hi = int(0.05 * (n - 1)), int(math.ceil(0.95 * (n - 1)))
    ordered = np.partition(points_t, (lo, hi), axis=1)
    span = ordered[:, hi] - ordered[:, lo]
    return math.sqrt(float(span @ span))


def _squared_residuals(sr: np.ndarray, t: np.ndarray, src_t: np.ndarray, dst_t: np.ndarray) -> np.ndarray:
    """(B, M) squared distances of hypotheses ``sr`` (B, 3, 3), ``t`` (B, 3) on points (3, M)."""
    b, m = sr.shape[0], src_t.shape[1]
    diff = (sr.reshape(3 * b, 3) @ src_t).reshape(b, 3, m)  # one GEMM, not B small matmuls
    diff += t[:, :, None]
    diff -= dst_t
    diff *= diff
    return diff.sum(axis=1)


def _hypotheses_needed(inlier_ratio: float, sample_size: int, confidence: float, cap: int) -> int:
    """RANSAC's N = log(1 - p) / log(1 - w^k), capped."""
    good = inlier_ratio**sample_size
    if good <= 0.0:
        return cap
    if good >= 1.0:
        return 0
    return min(cap, int(math.ceil(math.log(1.0 - confidence) / math.log1p(-good))))


def _sample_hypotheses(
    src: np.ndarray,
    dst: np.ndarray,
    sub_src_t: np.ndarray,
    sub_dst_t: np.ndarray,
    sub_w: np.ndarray | None,
    thr2: float,
    gen: np.random.Generator,
    *,
    sample_size: int,
    batch_size: int,
    confidence: float,
    max_iterations: int,
) -> tuple[np.ndarray | None, np.ndarray | None, int]:
    """Batches of minimal-sample hypotheses scored on the subset, with adaptive stopping.

    Returns the best hypothesis as ``(s R (3, 3), t (3,))`` (both None if every sample was
    degenerate) and the number of hypotheses evaluated.
    """
    n = src.shape[0]
    total_w = float(sub_src_t.shape[1]) if sub_w is None else float(sub_w.sum())
    best_cost, best_sr, best_t = math.inf, None, None
    best_ratio = 0.0
    needed, done = max_iterations, 0
    batch = batch_size
    while done < needed:
        b = min(batch, needed - done)
        batch *= 2  # small first batch (easy inputs stop there), growing for hard ones
        idx = gen.integers(0, n, (b, sample_size))
        rot, trans, scale = _solve_stack(src[idx], dst[idx], None)
        sr = rot * scale[:, None, None]
        r2 = _squared_residuals(sr, trans, sub_src_t, sub_dst_t)
        inside = r2 <= thr2
        truncated = np.fmin(r2, thr2)  # MSAC: inliers by residual, outliers by the threshold
        if sub_w is None:
            counts, cost = inside.sum(axis=1), truncated.sum(axis=1)
        else:
            counts, cost = inside @ sub_w, truncated @ sub_w
        cost[~(scale > 0)] = np.inf  # coincident samples (scale 0); `~(>)` also catches NaN
        done += b
        winner = int(np.argmin(cost))
        if cost[winner] < best_cost:
            best_cost, best_sr, best_t = float(cost[winner]), sr[winner], trans[winner]
        best_ratio = max(best_ratio, float(counts.max()) / total_w)
        needed = _hypotheses_needed(best_ratio, sample_size, confidence, max_iterations)
    return best_sr, best_t, done


class _Refit(NamedTuple):
    """A least-squares refit on an inlier set, with every point's squared residual."""

    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    sv: np.ndarray
    r2: np.ndarray
    in_src_t: np.ndarray

    @classmethod
    def on(
        cls, inliers: np.ndarray, src_t: np.ndarray, dst_t: np.ndarray, weights: np.ndarray | None
    ) -> _Refit:
        in_src_t = np.compress(inliers, src_t, axis=1)
        rotation, translation, scale, sv = _solve_columns(
            in_src_t, np.compress(inliers, dst_t, axis=1), None if weights is None else weights[inliers]
        )
        r2 = _squared_residuals((scale * rotation)[None], translation[None], src_t, dst_t)[0]
        return cls(rotation, translation, scale, sv, r2, in_src_t)


SCALE_ESTIMATES = ("umeyama", "inverse")
EXTENT_SOURCES = ("nocs", "depth")


def _inverse_scale(in_src_t: np.ndarray, in_dst_t: np.ndarray, w: np.ndarray | None, rotation: np.ndarray,
                   umeyama_scale: float) -> tuple[float, np.ndarray]:
    """Scale and translation of the inverse fit (points -> NOCS), inverted: ``var(dst) / tr(DS)``.

    Umeyama's ``tr(DS) / var(src)`` minimises the residuals in the points' space and so treats the
    NOCS values as exact: noise on them inflates ``var(src)`` and shrinks the scale by
    ``var(true NOCS) / var(noisy NOCS)`` (regression dilution). The cross term ``tr(DS)`` does not
    grow with noise that is independent of the points, so ``var(dst) / tr(DS)`` is unbiased when
    the NOCS values carry the noise (a network's) and the depth points little (millimetres).
    The rotation is the same in both directions; ``tr(DS) = umeyama_scale * var(src)``.
    """
    w = np.full(in_src_t.shape[1], 1.0 / in_src_t.shape[1]) if w is None else w / w.sum()
    mu_src, mu_dst = in_src_t @ w, in_dst_t @ w
    src_c, dst_c = in_src_t - mu_src[:, None], in_dst_t - mu_dst[:, None]
    var_src = float(np.einsum("ij,ij,j->", src_c, src_c, w))
    var_dst = float(np.einsum("ij,ij,j->", dst_c, dst_c, w))
    scale = var_dst / (umeyama_scale * var_src)
    return scale, mu_dst - scale * (rotation @ mu_src)


def _on_one_blas_thread(fit):
    """Run ``fit`` with numpy's BLAS on one thread (``nocs_studio.runtime``: its products are tiny)."""
    @functools.wraps(fit)
    def on_one_thread(*args, **kwargs):
        with one_blas_thread():
            return fit(*args, **kwargs)
    return on_one_thread


@_on_one_blas_thread
def _percentile_extents(centred_t: np.ndarray, percentile: float) -> np.ndarray:
    """(3,) ``2 * percentile(|x|)`` per row of (3, n) object-frame coordinates (NOCS - 0.5)."""
    half = np.abs(centred_t)
    k = min(half.shape[1] - 1, int(round(percentile / 100.0 * (half.shape[1] - 1))))
    return 2.0 * np.partition(half, k, axis=1)[:, k]


def fit_similarity(
    nocs: np.ndarray,
    points: np.ndarray,
    *,
    rng: np.random.Generator | int | None = None,
    weights: np.ndarray | None = None,
    inlier_threshold: float = 0.1,
    inlier_threshold_m: float | None = None,
    confidence: float = 0.999,
    max_iterations: int = 1000,
    sample_size: int = 3,
    batch_size: int = 20,
    scoring_points: int = 192,
    refits: int = 4,
    refit_points: int = 4096,
    scale_estimate: str = "umeyama",
    extent_percentile: float = 98.0,
    extents_from: str = "nocs",
    min_inlier_ratio: float = 0.1,
) -> SimilarityFit:
    """Robustly fit ``points ~ s R (nocs - 0.5) + t`` and the object's NOCS box extents.

    See the module docstring for the algorithm.

    Args:
        nocs: (N, 3) NOCS coordinates in [0, 1].
        points: (N, 3) camera-frame points in metres (back-projected depth), z > 0.
        rng: a ``np.random.Generator`` (used, and so advanced), a seed, or None for the fixed
            ``DEFAULT_SEED``; the fit is deterministic for a given seed.
        weights: optional (N,) non-negative confidence per correspondence, used by the scoring
            and the refits; zero-weight points are ignored (never sampled, never inliers, not
            counted in the inlier ratio).
        inlier_threshold: inlier distance as a fraction of the object's robust size (the
            diagonal of the 5-95 percentile box of the depth points).
        inlier_threshold_m: absolute inlier distance in metres; overrides ``inlier_threshold``.
        confidence: probability of drawing at least one all-inlier sample (adaptive stopping).
        max_iterations: the most hypotheses evaluated.
        sample_size: points per minimal sample (3, the minimum for a similarity, needs the fewest
            hypotheses; more points give steadier hypotheses under noise).
        batch_size: hypotheses solved and scored together.
        scoring_points: size of the random subset used for preemptive scoring.
        refits: most refit / re-classify rounds on the inliers.
        refit_points: with more than twice this many points, the refit rounds use a random
            draw of about this many; the final pose classifies all of them.
        scale_estimate: ``umeyama`` (least squares in the points' space, exact NOCS values) or
            ``inverse`` (of the inverse fit: unbiased when the NOCS values are noisy, as a
            network's are; see ``_inverse_scale``), for the final pose; the RANSAC and the
            refits use Umeyama's either way, so the inliers and the rotation do not depend on it.
        extent_percentile: percentile of the inliers' ``|nocs - 0.5|`` (or of their object-frame
            depth points) giving half-extents.
        extents_from: ``nocs`` (the NOCS values: exact ones, as ground truth has) or ``depth``
            (the inlier depth points in the fitted object frame: for a network's NOCS maps,
            whose values near the silhouette fall short).
        min_inlier_ratio: fewer inliers than this fraction of the (positive-weight) points, or
            fewer than 4, raises ``FitError``.

    Returns:
        The ``SimilarityFit``.

    Raises:
        FitError: on degenerate input or when no hypothesis explains enough of the points.
    """
    nocs, points, weights = _validated_inputs(nocs, points, weights)
    if scale_estimate not in SCALE_ESTIMATES:
        raise ValueError(f"scale_estimate must be one of {SCALE_ESTIMATES}, got {scale_estimate!r}")
    if extents_from not in EXTENT_SOURCES:
        raise ValueError(f"extents_from must be one of {EXTENT_SOURCES}, got {extents_from!r}")
    if sample_size < 3 or max_iterations < 1 or batch_size < 1 or refit_points < 4:
        raise ValueError(f"need sample_size >= 3, max_iterations >= 1, batch_size >= 1 and refit_points >= 4, "
                         f"got {sample_size}, {max_iterations}, {batch_size} and {refit_points}")
    gen = _as_generator(rng)
    n_total = nocs.shape[0]
    keep_mask = None
    if weights is not None:
        keep_mask = weights > 0
        if keep_mask.all():
            keep_mask = None
        else:
            nocs, points, weights = nocs[keep_mask], points[keep_mask], weights[keep_mask]
            if nocs.shape[0] < 4:
                raise FitError(f"need at least 4 correspondences with positive weight, "
                               f"got {nocs.shape[0]}")
    n = nocs.shape[0]
    src = nocs - 0.5
    src_t = np.ascontiguousarray(src.T)
    dst_t = np.ascontiguousarray(points.T)

    # Preemptive scoring subset (drawn with replacement: cheap, duplicates are harmless).
    if n > scoring_points:
        subset = gen.integers(0, n, scoring_points)
        sub_src_t, sub_dst_t = src_t[:, subset], dst_t[:, subset]
        sub_w = None if weights is None else weights[subset]
    else:
        sub_src_t, sub_dst_t, sub_w = src_t, dst_t, weights
    if inlier_threshold_m is not None:
        threshold_m = float(inlier_threshold_m)
    else:
        threshold_m = inlier_threshold * _robust_size_m(sub_dst_t)
    if not threshold_m > 0:
        _raise_degenerate(src, points, f"inlier threshold must be positive, got {threshold_m:.3g} m")
    thr2 = threshold_m * threshold_m

    best_sr, best_t, iterations = _sample_hypotheses(
        src, points, sub_src_t, sub_dst_t, sub_w, thr2, gen,
        sample_size=sample_size, batch_size=batch_size, confidence=confidence,
        max_iterations=max_iterations,
    )
    if best_sr is None:
        _raise_degenerate(src, points, "every sampled hypothesis was degenerate")
    all_src_t, all_dst_t = src_t, dst_t
    if n > 2 * refit_points:
        pick = gen.random(n) < refit_points / n  # about refit_points of them, in one O(n) pass
        src_t, dst_t = np.compress(pick, src_t, axis=1), np.compress(pick, dst_t, axis=1)
        weights = None if weights is None else weights[pick]
    n_fit = src_t.shape[1]
    inliers = _squared_residuals(best_sr[None], best_t[None], src_t, dst_t)[0] <= thr2

    min_inliers = max(4, int(math.ceil(min_inlier_ratio * n_fit)))
    rounds = max(1, refits)
    for round_index in range(rounds):
        n_in = int(np.count_nonzero(inliers))
        if n_in < min_inliers:
            _raise_degenerate(
                src, points,
                f"only {n_in} of {n_fit} correspondences agree with any hypothesis (need {min_inliers}, "
                f"threshold {threshold_m * 1000:.3g} mm): NOCS and depth do not match",
            )
        refit = _Refit.on(inliers, src_t, dst_t, weights)
        refined = refit.r2 <= thr2
        if round_index == rounds - 1 or np.array_equal(refined, inliers):
            break  # out of rounds: report the set the last refit used
        inliers = refined
    if not refit.scale > 0 or refit.sv[1] < (MIN_SPREAD_RATIO * MIN_SPREAD_RATIO) * refit.sv[0]:
        _raise_degenerate(
            src, points, "the inliers are (near-)collinear: the rotation about their line is undetermined"
        )

    rotation, translation, scale = refit.rotation, refit.translation, refit.scale
    if extents_from == "nocs":
        extents = _percentile_extents(refit.in_src_t, extent_percentile)
    if scale_estimate == "inverse":
        in_weights = None if weights is None else weights[inliers]
        scale, translation = _inverse_scale(refit.in_src_t, np.compress(inliers, dst_t, axis=1), in_weights,
                                            rotation, scale)
    r2 = refit.r2
    if scale_estimate == "inverse" or n_fit < n:  # another pose than the refit's, or points it did not see
        r2 = _squared_residuals((scale * rotation)[None], translation[None], all_src_t, all_dst_t)[0]
    if n_fit < n:  # the refits saw a draw: the final pose classifies every point
        inliers = r2 <= thr2
        n_in = int(np.count_nonzero(inliers))
    rms = math.sqrt(float(r2 @ inliers) / n_in)
    if extents_from == "depth":  # the final inliers in the final pose's object frame
        local = rotation.T @ (np.compress(inliers, all_dst_t, axis=1) - translation[:, None]) / scale
        extents = _percentile_extents(local, extent_percentile)
    if keep_mask is not None:
        full = np.zeros(n_total, bool)
        full[keep_mask] = inliers
        inliers = full
    return SimilarityFit(
        rotation=rotation,
        translation=translation,
        scale=float(scale),
        extents=extents,
        inliers=inliers,
        inlier_ratio=n_in / n,
        rms_residual_m=rms,
        iterations=iterations,
        threshold_m=threshold_m,
    )
