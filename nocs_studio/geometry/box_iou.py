"""Exact 3D IoU of oriented boxes: the true volume of the intersection of two posed NOCS boxes.

The 2019 NOCS code (and its "fixed" variant) compares axis-aligned boxes in the camera frame, which
is not the overlap of the objects' boxes. Here each box is the cuboid ``box_corners(extents)``
mapped by its 4x4 ``RT`` (any invertible affine map works, so a parallelepiped is fine too), and
the IoU is computed from the exact volume of the convex polytope ``A ∩ B``.

Why hand-written: the evaluator needs thousands of pairs per call (every prediction against every
ground truth, times 20 rotations for symmetric classes). Per-pair qhull (``scipy.spatial``
``HalfspaceIntersection`` + ``ConvexHull``, with a linear program for the interior point it needs)
costs about 2 ms a pair here, and none of the installed libraries (scipy, open3d, trimesh) has a
batched convex-polytope intersection. This module does all pairs at once in numpy, with
fixed-size arrays and no Python loop per pair.

Method. ``A ∩ B`` is the intersection of 12 half-spaces: 6 slabs ``lo_k <= m_k . x <= hi_k`` with
unit normals ``m_k`` (3 per box). By the divergence theorem with the origin ``o``, its volume is
``sum over faces (1/3) h_f area_f``; writing each face's area as a sum over its boundary edges
turns this into a sum over the polytope's edges, each of which lies on the line where two of the
12 planes meet. For planes F, G (offsets ``d`` from ``o``, normals with cosine ``c``) the part of
their line inside all other slabs is a segment of parameter length ``dt`` along ``n_F x n_G``
(Liang-Barsky clipping), and it contributes ``dt * (2 d_F d_G - c (d_F^2 + d_G^2)) / 6``. Lines
that are not edges of ``A ∩ B`` are clipped away, so summing over the 60 candidate lines (15 pairs
of slab axes x 4 sign choices) gives the exact volume with no vertex enumeration, no sorting and
no topology. Parallel planes have no line and add nothing.

Robustness. Degenerate configurations (identical boxes, shared or touching faces, an edge lying in
a face) would make the clipping decide "on the boundary" cases by rounding noise, so B's six faces
are moved inwards by distinct tiny offsets (a few 1e-12 of the pair's size). This removes every
such coincidence and changes the volume by about 1e-10 relative: identical boxes give IoU
``1 - O(1e-10)``. Nearly parallel faces (angle below 1e-8 rad) are made exactly parallel, because
their ill-conditioned crossings would cost more than the tilt (see ``_snap_to``); above that angle
the error is about ``1e-15 / angle`` relative. All formulas are written in forms that stay
well-conditioned for nearly parallel planes.
"""

from __future__ import annotations

import numpy as np

_PAIR_I, _PAIR_J = np.triu_indices(6, k=1)
"""The 15 pairs of slab axes (0-2: box A's, 3-5: box B's) whose planes meet in candidate lines."""

_OTHER_AXES = np.array([[k for k in range(6) if k not in (i, j)] for i, j in zip(_PAIR_I, _PAIR_J)])
"""(15, 4): for each pair, the slabs that clip its lines (a line lies in its own two slabs)."""

_PAIR_OF = np.zeros((6, 6), dtype=int)
_PAIR_OF[_PAIR_I, _PAIR_J] = _PAIR_OF[_PAIR_J, _PAIR_I] = np.arange(15)
"""Index of the unordered pair {i, j} in ``_PAIR_I, _PAIR_J``."""

_TRIPLE_A, _TRIPLE_B, _TRIPLE_C = np.array([t for t in np.ndindex(6, 6, 6) if t[0] < t[1] < t[2]]).T
"""The 20 sorted triples of slab axes; ``det[m_a, m_b, m_c]`` is computed once per triple."""


def _slope_table() -> tuple[np.ndarray, np.ndarray]:
    """(15, 4) triple index and sign with ``m_k . (m_i x m_j) = det[m_i, m_j, m_k] = sign det[sorted]``."""
    triple_of = {tuple(t): n for n, t in enumerate(zip(_TRIPLE_A, _TRIPLE_B, _TRIPLE_C))}
    index, sign = np.zeros((15, 4), dtype=int), np.zeros((15, 4))
    for p, (i, j) in enumerate(zip(_PAIR_I, _PAIR_J)):
        for q, k in enumerate(_OTHER_AXES[p]):
            index[p, q] = triple_of[tuple(sorted((i, j, k)))]
            # Parity of the permutation sorting (i, j, k): count inversions.
            sign[p, q] = (-1.0) ** (int(i > j) + int(i > k) + int(j > k))
    return index, sign


_SLOPE_TRIPLE, _SLOPE_SIGN = _slope_table()

_SHRINK_LO = np.array([1.61, 1.13, 1.83]) * 2e-12
_SHRINK_HI = np.array([1.00, 1.37, 1.19]) * 2e-12
"""Inward moves of B's 6 faces, in units of the pair's size (see ``_slabs``); distinct so that no
shared face, edge or corner survives (the same move for all faces would keep an edge of B on a
plane of A that bisects its two faces). Measured: with moves of 1e-15 instead of 2e-12,
rounding noise starts to decide ties wrongly."""

_SNAP_SIN = 1e-8
"""B's face normals within this angle (radians) of one of A's are made exactly parallel to it."""

_CHUNK = 1024
"""Pairs per vectorised batch of the volume computation."""

_PARALLEL_SIN2 = 1e-20
"""Planes whose normals' cross product has a smaller squared norm are treated as parallel; the
volume a skipped line could carry is below sin(angle) times the pair's volume, i.e. < 1e-10."""


def oriented_box_intersection_volume(
    rt_a: np.ndarray, extents_a: np.ndarray, rt_b: np.ndarray, extents_b: np.ndarray
) -> np.ndarray:
    """Volume of the intersection of posed NOCS boxes, vectorised and broadcasting.

    Args:
        rt_a, rt_b: (..., 4, 4) NOCS poses ``[[s R, t], [0, 0, 0, 1]]`` (the uniform scale folded
            into the rotation block; any invertible 3x3 block is accepted).
        extents_a, extents_b: (..., 3) NOCS box extents; a box is ``box_corners(extents)``
            mapped by its pose. Leading dimensions of all four broadcast together.

    Returns:
        float64 array of the broadcast leading shape, in the cube of the poses' length unit
        (metres^3 for metric poses). Degenerate boxes give 0; non-finite inputs give NaN.
    """
    volume, _, _ = _volumes(rt_a, extents_a, rt_b, extents_b)
    return volume


def oriented_box_iou(
    rt_a: np.ndarray, extents_a: np.ndarray, rt_b: np.ndarray, extents_b: np.ndarray
) -> np.ndarray:
    """Exact 3D IoU of posed NOCS boxes, vectorised and broadcasting.

    Args:
        rt_a, rt_b: (..., 4, 4) NOCS poses ``[[s R, t], [0, 0, 0, 1]]``.
        extents_a, extents_b: (..., 3) NOCS box extents. Leading dimensions broadcast, e.g.
            ``rt_a`` (P, 1, K, 4, 4) against ``rt_b`` (1, G, 1, 4, 4).

    Returns:
        float64 IoU in [0, 1] of the broadcast leading shape (0 where both boxes are degenerate;
        NaN for non-finite inputs).
    """
    intersection, volume_a, volume_b = _volumes(rt_a, extents_a, rt_b, extents_b)
    union = volume_a + volume_b - intersection
    with np.errstate(divide="ignore", invalid="ignore"):
        iou = np.where(union > 0, intersection / np.where(union > 0, union, 1.0), 0.0)
    iou = np.clip(iou, 0.0, 1.0)
    return np.where(np.isnan(intersection), np.nan, iou)


def _volumes(rt_a, extents_a, rt_b, extents_b) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(intersection, volume of A, volume of B), each of the broadcast leading shape."""
    rt_a, extents_a, rt_b, extents_b = (np.asarray(x, dtype=np.float64) for x in (rt_a, extents_a, rt_b, extents_b))
    for name, rt in (("rt_a", rt_a), ("rt_b", rt_b)):
        if rt.ndim < 2 or rt.shape[-2:] != (4, 4):
            raise ValueError(f"{name} must have shape (..., 4, 4), got {rt.shape}")
    for name, ext in (("extents_a", extents_a), ("extents_b", extents_b)):
        if ext.ndim < 1 or ext.shape[-1] != 3:
            raise ValueError(f"{name} must have shape (..., 3), got {ext.shape}")
    shape = np.broadcast_shapes(rt_a.shape[:-2], extents_a.shape[:-1], rt_b.shape[:-2], extents_b.shape[:-1])

    def flat(x: np.ndarray, tail: tuple[int, ...]) -> np.ndarray:
        return np.broadcast_to(x, shape + tail).reshape((-1,) + tail)

    axes_a, centre_a = _half_axes(flat(rt_a, (4, 4)), flat(extents_a, (3,)))
    axes_b, centre_b = _half_axes(flat(rt_b, (4, 4)), flat(extents_b, (3,)))
    det_a = np.linalg.det(axes_a)
    det_b = np.linalg.det(axes_b)
    finite = np.isfinite(det_a) & np.isfinite(det_b) & np.isfinite(centre_a).all(-1) & np.isfinite(centre_b).all(-1)
    intersection = np.zeros(len(det_a))
    candidates = np.flatnonzero(finite & (det_a != 0) & (det_b != 0))
    if len(candidates):
        axes_a, axes_b = axes_a[candidates], axes_b[candidates]
        centre_a, centre_b = centre_a[candidates], centre_b[candidates]
        normals_a, half_a = _slab_normals(axes_a, det_a[candidates])
        normals_b, half_b = _slab_normals(axes_b, det_b[candidates])
        overlapping = ~_separated(normals_a, half_a, axes_a, normals_b, half_b, axes_b, centre_b - centre_a)
        keep = np.flatnonzero(overlapping)
        # Chunks keep the per-line work arrays in cache (about twice as fast as one big batch).
        for begin in range(0, len(keep), _CHUNK):
            chunk = keep[begin:begin + _CHUNK]
            intersection[candidates[chunk]] = _polytope_volume(*_slabs(
                normals_a[chunk], half_a[chunk], axes_a[chunk], centre_a[chunk],
                normals_b[chunk], half_b[chunk], axes_b[chunk], centre_b[chunk],
            ))
    intersection[~finite] = np.nan
    volume_a = np.where(finite, 8.0 * np.abs(det_a), np.nan)
    volume_b = np.where(finite, 8.0 * np.abs(det_b), np.nan)
    return intersection.reshape(shape), volume_a.reshape(shape), volume_b.reshape(shape)


def _half_axes(rt: np.ndarray, extents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3, 3) half-axis vectors as columns (the box is ``centre + axes @ [-1, 1]^3``), (N, 3) centre."""
    return rt[:, :3, :3] * (np.abs(extents)[:, None, :] / 2.0), rt[:, :3, 3]


def _slab_normals(axes: np.ndarray, det: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3, 3) unit face normals (rows, normal k pointing along axis k) and (N, 3) half-widths.

    Face k's normal is perpendicular to the two other axes; its distance from the centre is
    ``|det| / |cross of the other two axes|``.
    """
    cross = np.stack([np.cross(axes[:, :, (k + 1) % 3], axes[:, :, (k + 2) % 3]) for k in range(3)], axis=1)
    norm = np.linalg.norm(cross, axis=-1)
    normals = cross * (np.sign(det)[:, None] / norm)[:, :, None]
    return normals, np.abs(det)[:, None] / norm


def _separated(normals_a, half_a, axes_a, normals_b, half_b, axes_b, offset) -> np.ndarray:
    """(N,) bool: a face normal of either box separates them (a cheap, conservative disjointness test)."""
    reach_b = np.abs(normals_a @ axes_b).sum(-1)   # B's half-width along each of A's normals
    reach_a = np.abs(normals_b @ axes_a).sum(-1)
    gap_a = np.abs((normals_a @ offset[:, :, None])[..., 0]) - half_a - reach_b
    gap_b = np.abs((normals_b @ offset[:, :, None])[..., 0]) - half_b - reach_a
    return (gap_a > 0).any(-1) | (gap_b > 0).any(-1)


def _slabs(normals_a, half_a, axes_a, centre_a, normals_b, half_b, axes_b, centre_b):
    """The 6 slabs ``lo <= m . x <= hi`` of both boxes, relative to an origin near them, B shrunk
    (see ``_SHRINK_LO``) and its normals snapped to A's where nearly parallel (see ``_snap_to``).

    Returns:
        (N, 6, 3) unit normals (A's three, then B's), (N, 6) ``lo`` and (N, 6) ``hi``.
    """
    radius_a = np.linalg.norm(axes_a, axis=(1, 2))   # half-diagonal of a cuboid
    radius_b = np.linalg.norm(axes_b, axis=(1, 2))
    # The origin at the smaller box's centre keeps the coordinates (and the cancellation) small.
    origin = np.where((radius_a <= radius_b)[:, None], centre_a, centre_b)
    # Rounding grows with the boxes' sizes and with their distance from the camera (subtracting
    # the origin); the shrink must stay well above it.
    scale = radius_a + radius_b + 0.01 * (np.linalg.norm(centre_a, axis=-1) + np.linalg.norm(centre_b, axis=-1))
    normals_b = _snap_to(normals_b, normals_a)
    mid_a = np.einsum("nkc,nc->nk", normals_a, centre_a - origin)
    mid_b = np.einsum("nkc,nc->nk", normals_b, centre_b - origin)
    normals = np.concatenate([normals_a, normals_b], axis=1)
    lo = np.concatenate([mid_a - half_a, mid_b - half_b + _SHRINK_LO * scale[:, None]], axis=1)
    hi = np.concatenate([mid_a + half_a, mid_b + half_b - _SHRINK_HI * scale[:, None]], axis=1)
    return normals, lo, hi


def _snap_to(normals_b: np.ndarray, normals_a: np.ndarray) -> np.ndarray:
    """B's normals, each replaced by +-A's normal where the two are within ``_SNAP_SIN`` of parallel.

    An edge of A lying in a face of A that is nearly parallel to a face of B meets that face at a
    point known only to ``rounding / angle``; its neighbours compute the same vertex differently,
    so below about 1e-8 rad the mismatch would cost more volume (relative ``1e-15 / angle``) than
    tilting B's face onto A's (relative ``< angle``).
    """
    dots = normals_b @ np.swapaxes(normals_a, 1, 2)                               # (N, 3 of B, 3 of A)
    # The cosine cannot resolve 1e-8 rad; it only preselects, |m_b -+ m_a| decides.
    pair, axis_b, axis_a = np.nonzero(np.abs(dots) > 1.0 - 1e-12)
    sign = np.sign(dots[pair, axis_b, axis_a])[:, None]
    gap = normals_b[pair, axis_b] - sign * normals_a[pair, axis_a]
    near = (gap * gap).sum(-1) < _SNAP_SIN**2
    snapped = normals_b.copy()
    snapped[pair[near], axis_b[near]] = sign[near] * normals_a[pair[near], axis_a[near]]
    return snapped


def _polytope_volume(normals: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) volume of ``{x : lo <= normals . x <= hi}`` for 6 slabs (3 per box; see the module docstring).

    Arrays are laid out with the pair index last so that every numpy operation runs over long
    contiguous rows (the per-pair dimensions are tiny).
    """
    m = np.ascontiguousarray(normals.transpose(1, 2, 0))                          # (6, 3, N)
    lo, hi = np.ascontiguousarray(lo.T), np.ascontiguousarray(hi.T)               # (6, N)
    empty = (lo >= hi).any(0)   # a box thinner than the shrink: no volume
    m_i, m_j = m[_PAIR_I], m[_PAIR_J]                                             # (15, 3, N)
    cosine = (m_i * m_j).sum(1)                                                   # (15, N)
    direction = np.stack([
        m_i[:, 1] * m_j[:, 2] - m_i[:, 2] * m_j[:, 1],
        m_i[:, 2] * m_j[:, 0] - m_i[:, 0] * m_j[:, 2],
        m_i[:, 0] * m_j[:, 1] - m_i[:, 1] * m_j[:, 0],
    ], axis=1)                                                                    # m_i x m_j
    parallel = (direction * direction).sum(1) < _PARALLEL_SIN2                    # (15, N)
    # |m_i + m_j|^2 and |m_i - m_j|^2 from the vectors, not from the cosine: exact for near-parallel planes.
    sum_sq = np.where(parallel, 1.0, ((m_i + m_j) ** 2).sum(1))
    diff_sq = np.where(parallel, 1.0, ((m_i - m_j) ** 2).sum(1))

    triple = (m[_TRIPLE_A] * direction[_PAIR_OF[_TRIPLE_B, _TRIPLE_C]]).sum(1)    # (20, N)
    slope = triple[_SLOPE_TRIPLE] * _SLOPE_SIGN[:, :, None]                       # (15, 4, N): m_k . (m_i x m_j)
    slope[np.abs(slope) < 1e-200] = 1e-200   # (exactly) parallel to a clipping slab: bounds become huge
    inv_slope = 1.0 / slope
    lo_k, hi_k = lo[_OTHER_AXES], hi[_OTHER_AXES]
    rising = slope > 0
    enter = np.where(rising, lo_k, hi_k) * inv_slope                              # (15, 4, N)
    leave = np.where(rising, hi_k, lo_k) * inv_slope
    cos_ki = cosine[_PAIR_OF[_OTHER_AXES, _PAIR_I[:, None]]]                      # (15, 4, N)
    cos_kj = cosine[_PAIR_OF[_OTHER_AXES, _PAIR_J[:, None]]]
    along_plus = (cos_ki + cos_kj) * inv_slope                                    # m_k . (m_i + m_j) / slope
    along_minus = (cos_ki - cos_kj) * inv_slope

    volume = np.zeros(m.shape[-1])
    start = np.empty_like(enter)
    bound = np.empty_like(enter)
    for sign_i, sign_j in ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)):
        # Plane F: sign_i m_i . x = d_F and plane G: sign_j m_j . x = d_G; n_F +- n_G = sign_i (m_i +- s m_j).
        d_f = hi[_PAIR_I] if sign_i > 0 else -lo[_PAIR_I]                         # (15, N)
        d_g = hi[_PAIR_J] if sign_j > 0 else -lo[_PAIR_J]
        same = sign_i == sign_j
        plus_sq, minus_sq = (sum_sq, diff_sq) if same else (diff_sq, sum_sq)      # |n_F + n_G|^2, |n_F - n_G|^2
        along_sum, along_diff = (along_plus, along_minus) if same else (along_minus, along_plus)
        d_sum, d_diff = d_f + d_g, d_f - d_g
        # Edge weight 2 d_F d_G - c (d_F^2 + d_G^2), written without cancellation for c near +-1.
        weight = 0.25 * (d_sum * d_sum * minus_sq - d_diff * d_diff * plus_sq)
        weight[parallel] = 0.0
        # The line's point p0 = (d_F+d_G)/|n_F+n_G|^2 (n_F+n_G) + (d_F-d_G)/|n_F-n_G|^2 (n_F-n_G),
        # projected on each clipping normal and divided by the slope: the line's parameter origin.
        np.multiply(along_sum, (sign_i * d_sum / plus_sq)[:, None], out=start)
        np.multiply(along_diff, (sign_i * d_diff / minus_sq)[:, None], out=bound)
        start += bound
        t_enter = np.subtract(enter, start, out=bound).max(1)
        t_leave = np.subtract(leave, start, out=bound).min(1)
        length = np.maximum(t_leave - t_enter, 0.0)
        volume += (length * weight).sum(0)
    return np.where(empty, 0.0, np.maximum(volume / 6.0, 0.0))
