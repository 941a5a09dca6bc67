"""Exact oriented-box IoU: known answers, independent oracles (qhull, Monte Carlo), broadcasting."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection

from nocs_studio.geometry import (
    make_transform,
    oriented_box_intersection_volume,
    oriented_box_iou,
    posed_box_corners,
    random_rotation,
    rotation_about_y,
    rotation_from_axis_angle,
)


def _random_pose(
    rng: np.random.Generator, *, spread: float = 0.05, scale: tuple[float, float] = (0.1, 0.3)
) -> np.ndarray:
    """A NOCS pose near 1 m in front of the camera, with the scale folded into the rotation block."""
    return make_transform(random_rotation(rng), rng.normal(size=3) * spread + [0.0, 0.0, 1.0], rng.uniform(*scale))


def _random_extents(rng: np.random.Generator) -> np.ndarray:
    extents = rng.uniform(0.2, 1.0, 3)
    return extents / np.linalg.norm(extents)


def _qhull_volume(rt_a, extents_a, rt_b, extents_b) -> float:
    """Oracle: scipy's half-space intersection of the two boxes' hull facets, then its hull volume."""
    halfspaces = np.concatenate([
        ConvexHull(posed_box_corners(rt_a, extents_a)).equations,
        ConvexHull(posed_box_corners(rt_b, extents_b)).equations,
    ])
    normals, offsets = halfspaces[:, :3], halfspaces[:, 3]
    # Chebyshev centre: the deepest interior point (needed by HalfspaceIntersection).
    norms = np.linalg.norm(normals, axis=1, keepdims=True)
    lp = linprog([0, 0, 0, -1], A_ub=np.hstack([normals, norms]), b_ub=-offsets,
                 bounds=[(None, None)] * 3 + [(0, None)])
    if lp.status == 2:   # infeasible: no common point
        return 0.0
    assert lp.success
    if lp.x[3] < 1e-9:
        return 0.0
    return ConvexHull(HalfspaceIntersection(halfspaces, lp.x[:3]).intersections).volume


def _monte_carlo_iou(rng, rt_a, extents_a, rt_b, extents_b, samples: int) -> float:
    """Oracle: the fraction of uniform samples of A that fall in B gives the intersection volume."""
    local = rng.uniform(-0.5, 0.5, (samples, 3)) * extents_a
    points = local @ rt_a[:3, :3].T + rt_a[:3, 3]
    in_b = np.linalg.solve(rt_b[:3, :3], (points - rt_b[:3, 3]).T).T
    inside = np.all(np.abs(in_b) <= np.asarray(extents_b) / 2, axis=1).mean()
    volume_a = abs(np.linalg.det(rt_a[:3, :3])) * np.prod(extents_a)
    volume_b = abs(np.linalg.det(rt_b[:3, :3])) * np.prod(extents_b)
    intersection = inside * volume_a
    return intersection / (volume_a + volume_b - intersection)


def test_identical_boxes_give_one():
    rng = np.random.default_rng(0)
    rts = np.stack([_random_pose(rng) for _ in range(50)])
    extents = np.stack([_random_extents(rng) for _ in range(50)])
    np.testing.assert_allclose(oriented_box_iou(rts, extents, rts.copy(), extents.copy()), 1.0, atol=1e-9)


def test_box_symmetries_give_one():
    """The same box described by a rotated frame: 180 deg about an axis, 90 deg for a cube."""
    rng = np.random.default_rng(1)
    rt = _random_pose(rng)
    extents = _random_extents(rng)
    flipped = rt.copy()
    flipped[:3, :3] = rt[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    assert oriented_box_iou(rt, extents, flipped, extents) == pytest.approx(1.0, abs=1e-9)
    cube = np.full(3, 1 / np.sqrt(3))
    quarter = rt.copy()
    quarter[:3, :3] = rt[:3, :3] @ rotation_from_axis_angle([0.0, 0.0, 1.0], np.pi / 2)
    assert oriented_box_iou(rt, cube, quarter, cube) == pytest.approx(1.0, abs=1e-9)


def test_disjoint_and_touching_boxes_give_zero():
    rng = np.random.default_rng(2)
    rt = _random_pose(rng)
    extents = _random_extents(rng)
    far = rt.copy()
    far[:3, 3] += [1.0, 0.0, 0.0]
    assert oriented_box_iou(rt, extents, far, extents) == 0.0
    assert oriented_box_intersection_volume(rt, extents, far, extents) == 0.0
    # Face to face: shifted by exactly one extent along a box axis.
    touching = rt.copy()
    touching[:3, 3] += rt[:3, :3] @ [0.0, extents[1], 0.0]
    assert oriented_box_iou(rt, extents, touching, extents) == pytest.approx(0.0, abs=1e-9)


def test_aligned_boxes_match_the_product_of_overlaps():
    """Boxes sharing one rotation: the overlap is a box, whatever common similarity poses them."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        centre_a, centre_b = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, 3)
        extents_a, extents_b = rng.uniform(0.2, 1.0, 3), rng.uniform(0.2, 1.0, 3)
        # Some axes share a face plane or are offset by whole extents: degenerate on purpose.
        centre_b[0] = centre_a[0] + (extents_a[0] - extents_b[0]) / 2
        overlap = np.clip(
            np.minimum(centre_a + extents_a / 2, centre_b + extents_b / 2)
            - np.maximum(centre_a - extents_a / 2, centre_b - extents_b / 2), 0.0, None)
        intersection = np.prod(overlap)
        expected = intersection / (np.prod(extents_a) + np.prod(extents_b) - intersection)
        common = make_transform(random_rotation(rng), rng.normal(size=3), rng.uniform(0.1, 2.0))
        rt_a = common @ make_transform(np.eye(3), centre_a)
        rt_b = common @ make_transform(np.eye(3), centre_b)
        assert oriented_box_iou(rt_a, extents_a, rt_b, extents_b) == pytest.approx(expected, abs=1e-9)


def test_nearly_aligned_boxes_stay_accurate():
    """Rotations differing by 1e-12..1e-9 rad (as from rounding or a near-perfect prediction), with
    shared faces: the overlap is the aligned closed form up to about the angle."""
    rng = np.random.default_rng(11)
    for _ in range(40):
        rt_a = _random_pose(rng)
        extents_a = _random_extents(rng)
        shift = rng.uniform(-0.5, 0.5, 3) * extents_a * (rng.random(3) < 0.6)
        extents_b = extents_a * np.where(rng.random(3) < 0.5, 1.0, rng.uniform(0.5, 1.0, 3))
        overlap = np.clip(np.minimum(extents_a / 2, shift + extents_b / 2)
                          - np.maximum(-extents_a / 2, shift - extents_b / 2), 0.0, None)
        scale = np.cbrt(np.linalg.det(rt_a[:3, :3]))
        for angle in (1e-12, 1e-10, 1e-9, 3e-9):
            rt_b = rt_a.copy()
            rt_b[:3, :3] = rt_a[:3, :3] @ rotation_from_axis_angle(rng.normal(size=3), angle)
            rt_b[:3, 3] += rt_a[:3, :3] @ shift
            got = oriented_box_intersection_volume(rt_a, extents_a, rt_b, extents_b) / scale**3
            assert got == pytest.approx(np.prod(overlap), abs=1e-8 * np.prod(extents_a))


def test_cube_rotated_45_degrees_about_y_gives_the_octagon_prism_ratio():
    # Two unit squares, one turned by 45 deg: the overlap is a regular octagon of area 2 (sqrt 2 - 1).
    octagon = 2 * (np.sqrt(2) - 1)
    expected = octagon / (2 - octagon)
    for scale in (1.0, 0.3):
        rt_a = make_transform(np.eye(3), [0.1, -0.2, 1.5], scale)
        rt_b = make_transform(rotation_about_y(np.pi / 4), [0.1, -0.2, 1.5], scale)
        assert oriented_box_iou(rt_a, np.ones(3), rt_b, np.ones(3)) == pytest.approx(expected, abs=1e-9)
        assert oriented_box_intersection_volume(rt_a, np.ones(3), rt_b, np.ones(3)) == pytest.approx(
            octagon * scale**3, rel=1e-9)


def test_turned_cube_with_edges_in_a_face_plane():
    """A cube turned 45 deg about y, centred on the face x = 0.5 of a 1 x 1 x 2 box: exactly half of it
    is inside, and two of its vertical edges lie in that face, which bisects their faces' angle (the
    case a uniform perturbation of the faces cannot separate). Posed by random similarities, so that
    rounding noise differs from pose to pose."""
    rng = np.random.default_rng(10)
    common = np.stack([np.eye(4)] + [make_transform(random_rotation(rng), rng.normal(size=3), rng.uniform(0.05, 2.0))
                                     for _ in range(200)])
    rt_a = common @ make_transform(np.eye(3), [0.0, 0.0, 0.0])
    rt_b = common @ make_transform(rotation_about_y(np.pi / 4), [0.5, 0.0, 0.0])
    extents_a = np.array([1.0, 1.0, 2.0])
    volume = oriented_box_intersection_volume(rt_a, extents_a, rt_b, np.ones(3)) / np.linalg.det(common[:, :3, :3])
    np.testing.assert_allclose(volume, 0.5, rtol=1e-9)
    np.testing.assert_allclose(oriented_box_iou(rt_a, extents_a, rt_b, np.ones(3)), 0.5 / 2.5, atol=1e-9)


def test_nested_boxes_give_the_volume_ratio():
    rng = np.random.default_rng(4)
    rt = _random_pose(rng)
    extents = _random_extents(rng)
    small = extents * [0.5, 0.8, 0.6]
    inner = rt.copy()
    inner[:3, 3] += rt[:3, :3] @ [0.0, (extents[1] - small[1]) / 2, 0.0]   # sharing the +y face
    for rt_small in (rt, inner):
        assert oriented_box_iou(rt, extents, rt_small, small) == pytest.approx(0.5 * 0.8 * 0.6, abs=1e-9)
        assert oriented_box_iou(rt_small, small, rt, extents) == pytest.approx(0.5 * 0.8 * 0.6, abs=1e-9)
    # A small box turned arbitrarily well inside a big one.
    tiny = make_transform(random_rotation(rng), rt[:3, 3], 0.01)
    volume_tiny = 0.01**3 * np.prod(extents)
    assert oriented_box_intersection_volume(rt, extents, tiny, extents) == pytest.approx(volume_tiny, rel=1e-9)


def test_random_boxes_match_qhull():
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(40):
        rt_a, rt_b = _random_pose(rng), _random_pose(rng)
        extents_a, extents_b = _random_extents(rng), _random_extents(rng)
        expected = _qhull_volume(rt_a, extents_a, rt_b, extents_b)
        got = oriented_box_intersection_volume(rt_a, extents_a, rt_b, extents_b)
        volume_a = np.linalg.det(rt_a[:3, :3]) * np.prod(extents_a)
        assert got == pytest.approx(expected, abs=1e-6 * volume_a)
        checked += expected > 0
    assert checked >= 20   # most pairs overlap, so the comparison is not all zeros


def test_random_boxes_match_monte_carlo():
    rng = np.random.default_rng(6)
    for _ in range(4):
        rt_a, rt_b = _random_pose(rng), _random_pose(rng)
        rt_b[:3, 3] = rt_a[:3, 3] + rng.normal(size=3) * 0.02
        extents_a, extents_b = _random_extents(rng), _random_extents(rng)
        expected = _monte_carlo_iou(rng, rt_a, extents_a, rt_b, extents_b, samples=200_000)
        got = oriented_box_iou(rt_a, extents_a, rt_b, extents_b)
        assert expected > 0.05
        assert got == pytest.approx(expected, abs=0.01)


def test_general_affine_boxes_match_qhull():
    """The block of RT may be any invertible matrix (a sheared box is a parallelepiped)."""
    rng = np.random.default_rng(7)
    for _ in range(10):
        rt_a, rt_b = np.eye(4), np.eye(4)
        rt_a[:3, :3], rt_b[:3, :3] = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
        rt_b[:3, 3] = rng.normal(size=3) * 0.3
        expected = _qhull_volume(rt_a, np.ones(3), rt_b, np.ones(3))
        got = oriented_box_intersection_volume(rt_a, np.ones(3), rt_b, np.ones(3))
        assert got == pytest.approx(expected, abs=1e-6)


def test_scale_folded_into_rt():
    """IoU is invariant under a common similarity; the volume scales with s^3."""
    rng = np.random.default_rng(8)
    rt_a, rt_b = _random_pose(rng, scale=(1, 1)), _random_pose(rng, scale=(1, 1))
    rt_a[:3, 3] = rt_b[:3, 3] + 0.1
    extents_a, extents_b = _random_extents(rng), _random_extents(rng)
    iou = oriented_box_iou(rt_a, extents_a, rt_b, extents_b)
    volume = oriented_box_intersection_volume(rt_a, extents_a, rt_b, extents_b)
    assert 0.05 < iou < 0.95
    for s in (0.05, 3.0):
        similarity = make_transform(random_rotation(rng), rng.normal(size=3), s)
        scaled_a, scaled_b = similarity @ rt_a, similarity @ rt_b
        assert oriented_box_iou(scaled_a, extents_a, scaled_b, extents_b) == pytest.approx(iou, abs=1e-9)
        assert oriented_box_intersection_volume(scaled_a, extents_a, scaled_b, extents_b) == pytest.approx(
            s**3 * volume, rel=1e-8)
    # Scaling one box's pose by s is the same box as scaling its extents by s.
    big = rt_a.copy()
    big[:3, :3] *= 1.7
    assert oriented_box_iou(big, extents_a, rt_b, extents_b) == pytest.approx(
        oriented_box_iou(rt_a, 1.7 * extents_a, rt_b, extents_b), abs=1e-12)


def test_broadcasting_matches_pairwise_calls():
    rng = np.random.default_rng(9)
    preds = np.stack([_random_pose(rng) for _ in range(3)])                       # P = 3
    gts = np.stack([_random_pose(rng) for _ in range(2)])                         # G = 2
    rotations = np.stack([make_transform(rotation_about_y(2 * np.pi * k / 5), np.zeros(3)) for k in range(5)])
    pred_extents = np.stack([_random_extents(rng) for _ in range(3)])
    gt_extents = np.stack([_random_extents(rng) for _ in range(2)])
    rt_a = preds[:, None, None] @ rotations[None, None]                           # (P, 1, K, 4, 4)
    got = oriented_box_iou(rt_a, pred_extents[:, None, None], gts[None, :, None], gt_extents[None, :, None])
    assert got.shape == (3, 2, 5) and got.dtype == np.float64
    for p in range(3):
        for g in range(2):
            for k in range(5):
                alone = oriented_box_iou(rt_a[p, 0, k], pred_extents[p], gts[g], gt_extents[g])
                assert got[p, g, k] == pytest.approx(alone, abs=1e-12)
    assert np.any(got > 0)
    assert oriented_box_iou(np.eye(4), np.ones(3), np.eye(4), np.ones(3)).shape == ()
    assert oriented_box_iou(np.zeros((0, 4, 4)), np.ones(3), np.eye(4), np.ones(3)).shape == (0,)


def test_degenerate_and_invalid_inputs():
    assert oriented_box_iou(np.eye(4), [1.0, 0.0, 1.0], np.eye(4), np.ones(3)) == 0.0
    assert oriented_box_iou(np.eye(4), np.zeros(3), np.eye(4), np.zeros(3)) == 0.0
    bad = np.eye(4)
    bad[0, 3] = np.nan
    assert np.isnan(oriented_box_iou(bad, np.ones(3), np.eye(4), np.ones(3)))
    with pytest.raises(ValueError, match="rt_a"):
        oriented_box_iou(np.eye(3), np.ones(3), np.eye(4), np.ones(3))
    with pytest.raises(ValueError, match="extents_b"):
        oriented_box_iou(np.eye(4), np.ones(3), np.eye(4), np.ones(2))
