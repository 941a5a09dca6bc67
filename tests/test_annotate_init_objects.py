"""Click initialisation: a known box's position, yaw and size recovered from the fused scene."""

from __future__ import annotations

import numpy as np
import pytest

from annotate.init_objects import InitError, click_to_world, init_box_from_click
from annotate.reconstruct import reconstruct
from annotate.sim_scan import simulate_tabletop_scan
from nocs_studio.categories import CAMERA, CAN, MUG
from nocs_studio.geometry import CAMERA_INTRINSICS, project, transform_points


@pytest.fixture(scope="module")
def scene():
    scan = simulate_tabletop_scan(frames=12, intrinsics=CAMERA_INTRINSICS.scaled(0.5), with_poses=True, seed=5)
    return scan, reconstruct(scan.sequence)


def _long_axis_angle_deg(pose_a: np.ndarray, size_a: np.ndarray, pose_b: np.ndarray, size_b: np.ndarray) -> float:
    """Angle between the two boxes' longer horizontal axes, modulo 180 degrees."""
    axis_a = pose_a[:3, 0] if size_a[0] >= size_a[2] else pose_a[:3, 2]
    axis_b = pose_b[:3, 0] if size_b[0] >= size_b[2] else pose_b[:3, 2]
    return float(np.degrees(np.arccos(np.clip(abs(axis_a @ axis_b), 0.0, 1.0))))


@pytest.mark.parametrize("with_normals, size_tolerance", [(True, 0.004), (False, 0.008)])
def test_clicked_boxes_are_recovered(scene, with_normals, size_tolerance):
    scan, result = scene
    normals = result.measured_normals if with_normals else None
    for box in scan.boxes:
        click = box.center + np.array([0.01, box.size_m[1] / 2, -0.01])  # on the top face, off centre
        init = init_box_from_click(result.measured_points, click, result.plane, normals=normals, class_id=CAMERA)
        np.testing.assert_allclose(init.world_pose[:3, 3], box.center, atol=size_tolerance)
        assert init.size_m[1] == pytest.approx(box.size_m[1], abs=size_tolerance)
        np.testing.assert_allclose(sorted(init.size_m[[0, 2]]), sorted(box.size_m[[0, 2]]), atol=size_tolerance)
        assert _long_axis_angle_deg(init.world_pose, init.size_m, box.world_pose, box.size_m) < 3.0
        np.testing.assert_allclose(init.world_pose[:3, 1], scan.up, atol=0.01)  # upright
        # the segment is this box's points only: all inside the (slightly grown) true box
        local = transform_points(np.linalg.inv(box.world_pose), result.measured_points[init.point_index])
        assert np.all(np.abs(local) < box.size_m / 2 + 0.015)


def test_a_pixel_click_through_the_frame_depth(scene):
    scan, result = scene
    box = scan.boxes[0]
    frame = scan.sequence[3]
    top = box.center + np.array([0.0, box.size_m[1] / 2, 0.0])
    u, v = project(transform_points(np.linalg.inv(scan.camera_to_world[3]), top[None]), frame.intrinsics)[0]
    click = click_to_world(u, v, frame.depth_m, frame.intrinsics, result.camera_to_world[3])
    assert np.linalg.norm(click - top) < 0.01
    init = init_box_from_click(result.measured_points, click, result.plane)
    np.testing.assert_allclose(init.world_pose[:3, 3], box.center, atol=0.01)


def test_symmetric_classes_snap_yaw_and_equal_extents(scene):
    scan, result = scene
    box = scan.boxes[1]
    click = box.center + [0, box.size_m[1] / 2, 0]
    init = init_box_from_click(result.measured_points, click, result.plane, class_id=CAN)
    assert init.yaw_rad == 0.0 and init.size_m[0] == init.size_m[2]
    assert init.size_m[0] == pytest.approx((box.size_m[0] + box.size_m[2]) / 2, abs=0.008)


def test_a_click_on_the_bare_table_is_refused(scene):
    scan, result = scene
    occupied = np.stack([b.center[[0, 2]] for b in scan.boxes])
    # a table point at least 25 cm from every box
    candidates = np.stack(np.meshgrid(np.linspace(-0.55, 0.55, 23), np.linspace(-0.4, 0.4, 17)), -1).reshape(-1, 2)
    far = candidates[np.min(np.linalg.norm(candidates[:, None] - occupied[None], axis=2), axis=1) > 0.5]
    assert len(far)
    with pytest.raises(InitError, match="no points above the support plane"):
        init_box_from_click(result.measured_points, np.array([far[0][0], 0.0, far[0][1]]), result.plane, radius_m=0.2)
    with pytest.raises(InitError, match="no depth at pixel"):
        click_to_world(5, 5, np.zeros((240, 320)), CAMERA_INTRINSICS.scaled(0.5), np.eye(4))


def _bowl_points(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A bowl on the plane y = 0: an outer wall (radius 0.1, 0-6 cm), an inner wall facing in, a thin floor."""
    angle = rng.uniform(0, 2 * np.pi, 3000)
    height = rng.uniform(0.0, 0.06, 3000)
    radius = np.where(np.arange(3000) < 1500, 0.1, 0.092)
    walls = np.stack([radius * np.cos(angle), height, radius * np.sin(angle)], axis=1)
    outward = np.stack([np.cos(angle), np.zeros(3000), np.sin(angle)], axis=1)
    normals = np.where((np.arange(3000) < 1500)[:, None], outward, -outward)  # the inner wall faces the axis
    floor = np.column_stack([rng.uniform(-0.02, 0.02, 6), np.full(6, 0.013), rng.uniform(-0.02, 0.02, 6)])
    return np.vstack([walls, floor]), np.vstack([normals, np.tile([0.0, 1.0, 0.0], (6, 1))])


def test_a_click_into_a_bowl_picks_the_bowl_and_its_box_ignores_the_inner_wall():
    from annotate.init_objects import segment_object
    from annotate.support_plane import SupportPlane

    points, normals = _bowl_points(np.random.default_rng(0))
    plane = SupportPlane(np.array([0.0, 1.0, 0.0]), 0.0, 1000, 0.001)
    click = np.array([0.0, 0.013, 0.0])  # the inside floor: a few isolated points
    index = segment_object(points, click, plane)
    assert len(index) >= 2300  # the walls above the table cut (12 mm)
    init = init_box_from_click(points, click, plane, normals=normals, class_id=2)
    # faces at the median of their points: on a round wall that is a little inside the rim
    np.testing.assert_allclose(init.size_m, [0.2, 0.06, 0.2], atol=0.012)
    np.testing.assert_allclose(init.world_pose[:3, 3], [0.0, 0.03, 0.0], atol=0.003)


def _mug_points(rng: np.random.Generator, handle_yaw: float, *, with_handle: bool = True):
    """A mug on the plane y = 0 (body radius 4 cm, 9 cm tall, a handle reaching 2.6 cm out at ``handle_yaw``)."""
    angle = rng.uniform(0, 2 * np.pi, 3000)
    radius = np.where(np.arange(3000) < 2000, 0.04, 0.036)  # outer wall, and the inner wall seen over the rim
    height = rng.uniform(0.0, 0.09, 3000)
    body = np.stack([radius * np.cos(angle), height, radius * np.sin(angle)], axis=1)
    outward = np.stack([np.cos(angle), np.zeros(3000), np.sin(angle)], axis=1)
    normals = np.where((np.arange(3000) < 2000)[:, None], outward, -outward)
    if not with_handle:
        return body, normals
    # a C-shaped handle in the mug's x-y plane, 8 mm wide, from the wall out to x = 6.6 cm
    t = rng.uniform(-np.pi / 2, np.pi / 2, 300)
    handle = np.stack([0.04 + 0.026 * np.cos(t), 0.045 + 0.025 * np.sin(t), rng.uniform(-0.004, 0.004, 300)], axis=1)
    turn = np.array([[np.cos(handle_yaw), 0, np.sin(handle_yaw)], [0, 1, 0], [-np.sin(handle_yaw), 0, np.cos(handle_yaw)]])
    handle = handle @ turn.T
    handle_normals = np.stack([np.cos(t), np.sin(t), np.zeros(300)], axis=1) @ turn.T  # its outer side
    return np.vstack([body, handle]), np.vstack([normals, handle_normals])


@pytest.mark.parametrize("handle_yaw_deg", [0.0, 100.0, 235.0])
def test_a_mugs_box_points_x_at_its_handle(handle_yaw_deg):
    from annotate.support_plane import SupportPlane

    yaw = np.radians(handle_yaw_deg)
    points, normals = _mug_points(np.random.default_rng(1), yaw)
    plane = SupportPlane(np.array([0.0, 1.0, 0.0]), 0.0, 1000, 0.001)
    init = init_box_from_click(points, np.array([0.0, 0.09, 0.04]), plane, normals=normals, class_id=MUG)
    handle_axis = np.array([np.cos(yaw), 0.0, -np.sin(yaw)])  # the mug's +x, turned by the yaw about y
    angle = np.degrees(np.arccos(np.clip(init.world_pose[:3, 0] @ handle_axis, -1.0, 1.0)))
    assert angle < 2.0  # the direction, not only the axis: a half-turn would put the handle behind
    # x spans the body and the handle's reach (4 + 6.6 cm), z the body's diameter (the faces at the
    # median of their points: on a round wall a little inside)
    np.testing.assert_allclose(init.size_m, [0.106, 0.09, 0.08], atol=0.006)


def test_no_handle_direction_without_one_handle_on_a_round_body():
    from annotate.init_objects import handle_direction

    rng = np.random.default_rng(2)
    body, _ = _mug_points(rng, 0.0, with_handle=False)
    assert handle_direction(body[:, [0, 2]]) is None  # nothing outside the wall
    # parts sticking out on opposite sides (two handles, or a neighbour's edges): no one direction
    one, _ = _mug_points(rng, 0.0)
    other, _ = _mug_points(rng, np.pi)
    assert handle_direction(np.vstack([one, other[3000:]])[:, [0, 2]]) is None
    # a neighbouring can merged into the segment: most points are not on one circle
    can = np.stack([0.1 + 0.03 * np.cos(t := rng.uniform(0, 2 * np.pi, 3000)), 0.03 * np.sin(t)], axis=1)
    assert handle_direction(np.vstack([one[:, [0, 2]], can])) is None


def test_a_coarse_scans_wall_noise_is_not_taken_for_the_handle():
    from annotate.init_objects import handle_direction

    # a mug seen at 160x120: the wall's points scatter by a few mm, out to 6-9 mm on every side
    rng = np.random.default_rng(4)
    yaw = np.radians(140.0)
    points, _ = _mug_points(rng, yaw)
    footprint = points[:, [0, 2]] + rng.normal(0.0, 0.0033, (len(points), 2))
    direction = handle_direction(footprint)
    assert direction is not None
    angle = np.degrees(np.arccos(np.clip(direction @ [np.cos(yaw), -np.sin(yaw)], -1.0, 1.0)))
    assert angle < 5.0
