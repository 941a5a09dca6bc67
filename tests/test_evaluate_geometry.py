"""3D IoU variants and pose errors of the evaluator against hand-computed answers."""

from __future__ import annotations

import numpy as np
import pytest

from nocs_studio.categories import BOTTLE, CAMERA, LAPTOP, MUG
from nocs_studio.evaluate import (
    box_iou,
    corner_box_iou,
    rotation_error_deg,
    symmetric_max_iou,
    symmetric_pair,
    symmetry_rotations,
    translation_error_cm,
)
from nocs_studio.geometry import make_transform, random_rotation, rotation_about_y, rotation_from_axis_angle


def _pose(translation, rotation=np.eye(3), scale=1.0) -> np.ndarray:
    return make_transform(rotation, translation, scale)


def test_fixed_iou_of_axis_aligned_boxes_is_the_closed_form():
    rng = np.random.default_rng(3)
    for _ in range(20):
        t_a, t_b = rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.2, 0.2, 3)
        s_a, s_b = rng.uniform(0.1, 0.5, 3), rng.uniform(0.1, 0.5, 3)
        overlap = np.clip(np.minimum(t_a + s_a / 2, t_b + s_b / 2) - np.maximum(t_a - s_a / 2, t_b - s_b / 2), 0, None)
        inter = np.prod(overlap)
        expected = inter / (np.prod(s_a) + np.prod(s_b) - inter)
        got = corner_box_iou(_pose(t_a), s_a, _pose(t_b), s_b, method="fixed")
        assert got == pytest.approx(expected, abs=1e-12)


def test_fixed_iou_uses_the_axis_aligned_hull_of_a_rotated_box():
    # A unit cube turned 45 deg about y has a sqrt(2) x 1 x sqrt(2) hull: I = 1, union = 2 + 1 - 1.
    turned = _pose([0, 0, 2], rotation_about_y(np.pi / 4))
    assert corner_box_iou(turned, np.ones(3), _pose([0, 0, 2]), np.ones(3), method="fixed") == pytest.approx(0.5)


def test_nocs2019_quirk_reduces_over_each_corners_coordinates():
    # Two 2x2x2 cubes, the second 1 further along z. Per corner k the quirk "interval" is
    # [min(x, y, z), max(x, y, z)] = [min(x, y), z]: corner order (+++, ++-, -++, -+-, +-+, +--, --+, ---)
    # gives lengths 10, 8, 12, 10, 12, 10, 12, 10 at z = 10 +- 1, and every length + 1 for the second
    # cube whose intervals contain the first's, so IoU = V1 / V2.
    near, far = _pose([0, 0, 10]), _pose([0, 0, 11])
    cube = np.full(3, 2.0)
    expected = (10 * 8 * 12 * 10 * 12 * 10 * 12 * 10) / (11 * 9 * 13 * 11 * 13 * 11 * 13 * 11)
    assert corner_box_iou(near, cube, far, cube, method="nocs2019") == pytest.approx(expected, rel=1e-12)
    # The correct axis-aligned IoU is 4 / 12, and does not depend on the distance to the camera.
    assert corner_box_iou(near, cube, far, cube, method="fixed") == pytest.approx(1 / 3)
    far_away = corner_box_iou(_pose([0, 0, 1000]), cube, _pose([0, 0, 1001]), cube, method="nocs2019")
    assert far_away > 0.99
    assert corner_box_iou(_pose([0, 0, 1000]), cube, _pose([0, 0, 1001]), cube, method="fixed") == pytest.approx(1 / 3)


def test_exact_iou_of_a_cube_and_its_45_degree_turn_is_one_over_sqrt2():
    # The cross-section is a square and its 45-degree turn: the octagon of area 2(sqrt2 - 1).
    turned = _pose([0.1, 0, 1.5], rotation_about_y(np.pi / 4), 0.2)
    upright = _pose([0.1, 0, 1.5], scale=0.2)
    got = box_iou(turned, np.ones(3), upright, np.ones(3), method="exact")
    assert got == pytest.approx(1 / np.sqrt(2), abs=1e-6)


def test_symmetry_rotations_start_at_identity_and_step_18_degrees():
    rotations = symmetry_rotations()
    assert rotations.shape == (20, 4, 4)
    assert np.array_equal(rotations[0], np.eye(4))
    np.testing.assert_allclose(rotations[5, :3, :3], rotation_about_y(np.pi / 2), atol=1e-15)
    np.testing.assert_allclose(rotations[:, 3], np.tile([0, 0, 0, 1], (20, 1)))


@pytest.mark.parametrize("method", ["fixed", "nocs2019", "exact"])
def test_symmetric_object_yawed_by_a_grid_angle_has_iou_one_and_no_rotation_error(method):
    rng = np.random.default_rng(7)
    rotation = random_rotation(rng)
    scales = np.array([0.3, 0.8, 0.5]) / np.linalg.norm([0.3, 0.8, 0.5])
    gt = _pose([0.05, -0.02, 0.9], rotation, 0.25)
    pred = gt @ symmetry_rotations()[7]   # yawed about the object's y by 7 * 18 degrees
    sym, asym = symmetric_pair([BOTTLE, CAMERA], [1, 1])
    assert sym and not asym
    ious = symmetric_max_iou(
        np.stack([pred, pred]), np.stack([scales, scales]), np.stack([gt, gt]), np.stack([scales, scales]),
        np.array([sym, asym]), method=method,
    )
    assert ious[0] == pytest.approx(1.0, abs=1e-9)
    assert ious[1] < 0.9   # a camera is not symmetric: the same yaw is a different box
    degrees = rotation_error_deg(np.stack([pred, pred]), np.stack([gt, gt]), np.array([sym, asym]))
    assert degrees[0] == pytest.approx(0.0, abs=1e-5)
    assert degrees[1] == pytest.approx(126.0, abs=1e-6)


def test_mug_counts_as_symmetric_only_with_its_handle_hidden():
    assert symmetric_pair([MUG, MUG, LAPTOP, CAMERA], [0, 1, 0, 0]).tolist() == [True, False, False, False]
    gt = _pose([0, 0, 1], scale=0.15)
    yawed = gt @ make_transform(rotation_about_y(np.radians(30)), np.zeros(3))
    hidden, visible = symmetric_pair([MUG, MUG], [0, 1])
    assert rotation_error_deg(yawed, gt, hidden) == pytest.approx(0.0, abs=1e-5)
    assert rotation_error_deg(yawed, gt, visible) == pytest.approx(30.0, abs=1e-9)


def test_rotation_and_translation_errors_by_hand():
    rotation = random_rotation(np.random.default_rng(1))
    gt = _pose([0.1, 0.2, 0.8], rotation, 0.3)
    tilt = rotation_from_axis_angle([1.0, 0.0, 0.0], np.radians(10))
    # The scale is folded into RT (det = s^3) and must not count as rotation.
    pred = _pose([0.13, 0.24, 0.8], rotation @ tilt, 0.17)
    assert rotation_error_deg(pred, gt, False) == pytest.approx(10.0, abs=1e-9)
    assert rotation_error_deg(pred, gt, True) == pytest.approx(10.0, abs=1e-9)   # the y axis tilts by 10
    assert translation_error_cm(pred, gt) == pytest.approx(5.0, abs=1e-9)        # (3, 4, 0) cm


def test_rotation_error_clips_rounding_instead_of_giving_nan():
    # A trace a hair above 3 would make arccos NaN (which passes every threshold in the public code).
    r = np.eye(4)
    r[:3, :3] *= 1.0 + 1e-15
    degrees = rotation_error_deg(np.stack([r, r]), np.stack([np.eye(4), np.eye(4)]), np.array([False, True]))
    assert np.all(np.isfinite(degrees)) and np.all(degrees < 1e-5)


def test_errors_broadcast_pairwise():
    rng = np.random.default_rng(2)
    preds = np.stack([_pose(rng.normal(size=3), random_rotation(rng)) for _ in range(3)])
    gts = np.stack([_pose(rng.normal(size=3), random_rotation(rng)) for _ in range(2)])
    matrix = rotation_error_deg(preds[:, None], gts[None], np.array([False, True])[None])
    assert matrix.shape == (3, 2)
    assert matrix[2, 1] == pytest.approx(rotation_error_deg(preds[2], gts[1], True))
    shifts = translation_error_cm(preds[:, None], gts[None])
    assert shifts[1, 0] == pytest.approx(100 * np.linalg.norm(preds[1, :3, 3] - gts[0, :3, 3]))
