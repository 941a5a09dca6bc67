"""Camera model, pose convention, boxes and categories against hand-computed answers."""

from __future__ import annotations

import numpy as np
import pytest

from nocs_studio import categories
from nocs_studio.geometry import (
    CAMERA_INTRINSICS,
    REAL275_INTRINSICS,
    Intrinsics,
    ObjectPose,
    backproject,
    backproject_image,
    box_corners,
    project,
    random_rotation,
    rotation_about_y,
    rotation_angle_deg,
    rotation_from_axis_angle,
    transform_points,
)


def test_intrinsics_presets_match_the_public_data():
    assert CAMERA_INTRINSICS.matrix.tolist() == [[577.5, 0, 319.5], [0, 577.5, 239.5], [0, 0, 1]]
    assert (REAL275_INTRINSICS.fx, REAL275_INTRINSICS.fy) == (591.0125, 590.16775)
    assert (REAL275_INTRINSICS.cx, REAL275_INTRINSICS.cy) == (322.525, 244.11084)
    assert (REAL275_INTRINSICS.width, REAL275_INTRINSICS.height) == (640, 480)


def test_backproject_known_pixels_and_project_back():
    k = Intrinsics(100.0, 200.0, 2.0, 1.0, 5, 3)
    depth = np.zeros((3, 5), np.float32)
    depth[1, 2] = 2.0   # the principal point: straight ahead
    depth[0, 4] = 1.0   # two pixels right, one up
    pts, (rows, cols) = backproject(depth, k)
    assert rows.tolist() == [0, 1] and cols.tolist() == [4, 2]
    np.testing.assert_allclose(pts, [[2 / 100, -1 / 200, 1.0], [0.0, 0.0, 2.0]])
    np.testing.assert_allclose(project(pts, k), [[4, 0], [2, 1]])
    img = backproject_image(depth, k)
    np.testing.assert_allclose(img[0, 4], pts[0])


def test_backproject_honours_mask_and_ignores_invalid_depth():
    depth = np.array([[1.0, 0.0, np.nan], [2.0, -1.0, 3.0]], np.float32)
    mask = np.array([[True, True, True], [False, True, True]])
    pts, (rows, cols) = backproject(depth, Intrinsics(1, 1, 0, 0, 3, 2), mask)
    assert list(zip(rows.tolist(), cols.tolist())) == [(0, 0), (1, 2)]
    assert pts[:, 2].tolist() == [1.0, 3.0]


def test_project_behind_camera_is_not_finite():
    uv = project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0]]), CAMERA_INTRINSICS)
    assert not np.isfinite(uv).any()


def test_scaled_intrinsics_keep_pixel_centres():
    half = CAMERA_INTRINSICS.scaled(0.5)
    assert (half.width, half.height, half.fx) == (320, 240, 288.75)
    # The optical axis hits the same point of the image: (c + 0.5) / size is unchanged.
    assert (half.cx + 0.5) / half.width == pytest.approx((CAMERA_INTRINSICS.cx + 0.5) / 640)


def test_object_pose_rt_convention_and_round_trip():
    rng = np.random.default_rng(0)
    r = random_rotation(rng)
    pose = ObjectPose(categories.MUG, r, [0.1, -0.2, 0.8], 0.25, [0.6, 0.5, 0.62], handle_visible=False)
    assert np.allclose(pose.rt[:3, :3], 0.25 * r) and pose.rt[3].tolist() == [0, 0, 0, 1]
    np.testing.assert_allclose(pose.size_m, [0.15, 0.125, 0.155])
    # NOCS centre (0.5, 0.5, 0.5) maps to the translation; NOCS (1, .5, .5) to t + s * R x-axis / 1.
    nocs = np.array([[0.5, 0.5, 0.5], [1.0, 0.5, 0.5]])
    cam = transform_points(pose.rt, nocs - 0.5)
    np.testing.assert_allclose(cam[0], pose.translation)
    np.testing.assert_allclose(cam[1], pose.translation + 0.5 * 0.25 * r[:, 0])
    back = ObjectPose.from_rt(pose.class_id, pose.rt, pose.extents, handle_visible=False)
    np.testing.assert_allclose(back.rotation, r, atol=1e-12)
    assert back.scale == pytest.approx(0.25) and back.handle_visible is False
    with pytest.raises(ValueError):
        pose.rt[0, 0] = 1.0   # read-only


def test_object_pose_from_rt_rejects_reflections():
    rt = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="determinant"):
        ObjectPose.from_rt(1, rt, [1, 1, 1])


def test_box_corners_order_and_posed_corners():
    c = box_corners(np.array([2.0, 4.0, 6.0]))
    assert c.shape == (8, 3)
    assert c[0].tolist() == [1, 2, 3] and c[7].tolist() == [-1, -2, -3]
    assert (c[:4, 1] > 0).all() and (c[4:, 1] < 0).all()   # top face first
    pose = ObjectPose(1, np.eye(3), [0, 0, 1], 0.5, [2.0, 4.0, 6.0])
    np.testing.assert_allclose(pose.corners()[0], [0.5, 1.0, 2.5])


def test_rotation_helpers():
    ry = rotation_about_y(np.pi / 2)
    np.testing.assert_allclose(ry @ [1, 0, 0], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(rotation_from_axis_angle([0, 2, 0], np.pi / 2), ry, atol=1e-12)
    assert rotation_angle_deg(np.eye(3), ry) == pytest.approx(90.0)
    r = random_rotation(np.random.default_rng(3))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert rotation_angle_deg(r, r) == 0.0   # clipped, never NaN


def test_categories_and_symmetry():
    assert categories.CLASS_NAMES[1:] == ("bottle", "bowl", "camera", "can", "laptop", "mug")
    assert [categories.is_symmetric(c) for c in range(1, 7)] == [True, True, False, True, False, False]
    assert categories.is_symmetric(categories.MUG, handle_visible=False)
    assert not categories.is_symmetric(categories.CAMERA, handle_visible=False)
    with pytest.raises(ValueError):
        categories.class_name(7)


def test_atomic_write_replaces_whole_file_and_keeps_readable_mode(tmp_path):
    from nocs_studio.io.atomic import atomic_write_bytes, atomic_write_text

    target = tmp_path / "sub" / "labels.json"
    atomic_write_text(target, "first")
    assert target.read_text() == "first" and target.stat().st_mode & 0o777 == 0o644
    target.chmod(0o640)
    atomic_write_bytes(target, b"second")
    assert target.read_bytes() == b"second" and target.stat().st_mode & 0o777 == 0o640
    assert [p.name for p in target.parent.iterdir()] == ["labels.json"]   # no temp file left
