"""Reconstruction: tracked camera poses against a known trajectory, fusion, support plane, gravity."""

from __future__ import annotations

import numpy as np
import pytest

from annotate.init_objects import init_box_from_click
from annotate.reconstruct import reconstruct
from annotate.sim_scan import look_at, simulate_tabletop_scan
from annotate.support_plane import view_target
from annotate.tracking import absolute_trajectory_error
from nocs_studio.geometry import (
    CAMERA_INTRINSICS,
    box_corners,
    make_transform,
    rotation_from_axis_angle,
    transform_points,
)

HALF_RES = CAMERA_INTRINSICS.scaled(0.5)  # 320x240 keeps the tests fast on two cores


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def test_ate_is_zero_for_a_rigidly_moved_copy_and_measures_offsets():
    reference = np.stack([look_at(np.array([np.cos(a), 0.5, np.sin(a)]), np.zeros(3)) for a in np.linspace(0, 2, 12)])
    motion = make_transform(rotation_from_axis_angle([1, 2, 3], 0.7), [0.3, -1.0, 2.0])
    moved = np.linalg.inv(motion)[None] @ reference
    ate, alignment = absolute_trajectory_error(moved, reference)
    assert ate < 1e-9
    np.testing.assert_allclose(alignment, motion, atol=1e-9)
    # cameras on a hexagon, +-2 cm along y on alternate ones: by symmetry no rotation or shift
    # reduces that, so the ATE is exactly 2 cm
    hexagon = np.stack([look_at(np.array([np.cos(a), 0.5, np.sin(a)]), np.zeros(3)) for a in np.arange(6) * np.pi / 3])
    noisy = hexagon.copy()
    noisy[:, 1, 3] += 0.02 * (-1) ** np.arange(6)
    assert absolute_trajectory_error(noisy, hexagon)[0] == pytest.approx(0.02, abs=1e-9)


def test_view_target_is_where_the_cameras_look():
    target = np.array([0.1, 0.2, -0.3])
    poses = np.stack([look_at(target + np.array([np.cos(a), 0.6, np.sin(a)]), target) for a in (0.0, 1.0, 2.5)])
    np.testing.assert_allclose(view_target(poses), target, atol=1e-9)


def test_sequence_poses_are_used_and_the_table_is_the_support_plane():
    scan = simulate_tabletop_scan(frames=8, intrinsics=HALF_RES, with_poses=True, seed=3)
    result = reconstruct(scan.sequence)
    assert result.pose_source == "sequence" and result.warnings == ()
    np.testing.assert_array_equal(result.camera_to_world, scan.camera_to_world)
    # the table top (y = 0, up = +y), not the floor that the cameras also see
    assert _angle_deg(result.plane.normal, scan.up) < 0.5
    assert abs(result.plane.offset) < 0.003
    np.testing.assert_allclose(result.gravity, -result.plane.normal)
    # the fused surface stands where the boxes are: the top of each box at its height
    for box in scan.boxes:
        local = transform_points(np.linalg.inv(box.world_pose), result.points)
        inside = np.all(np.abs(local[:, [0, 2]]) < box.size_m[[0, 2]] / 2 - 0.01, axis=1) & (local[:, 1] > 0)
        assert inside.sum() > 20
        assert np.max(local[inside, 1]) == pytest.approx(box.size_m[1] / 2, abs=0.008)
    vertices, triangles = result.scene_mesh()
    assert len(triangles) > 1000 and vertices.min(axis=0)[1] < 0.0 < vertices.max(axis=0)[1]


@pytest.mark.slow
def test_tracking_without_poses_60_noisy_frames_ate_under_1cm():
    scan = simulate_tabletop_scan(frames=60, intrinsics=HALF_RES, noise=True, with_poses=False, seed=0)
    assert scan.sequence.camera_to_world is None
    result = reconstruct(scan.sequence)
    assert result.pose_source == "odometry" and result.quality.tracked.all()
    assert result.warnings == ()
    ate, alignment = absolute_trajectory_error(result.camera_to_world, scan.camera_to_world)
    assert ate <= 0.01
    # gravity seen from each camera matches the truth (no alignment needed: the camera frames agree)
    for i in (0, 30, 59):
        true_in_camera = scan.camera_to_world[i, :3, :3].T @ -scan.up
        assert _angle_deg(result.camera_to_world[i, :3, :3].T @ result.gravity, true_in_camera) < 1.0
    # the table, taken to the true world frame, is at its height
    table_points = transform_points(alignment, result.points[np.abs(result.plane.height(result.points)) < 0.005])
    assert abs(np.median(table_points[:, 1])) < 0.005
    # a click on each box top in the tracked scene gives its box: every corner within 8 mm
    for box in scan.boxes:
        click = transform_points(np.linalg.inv(alignment), (box.center + [0, box.size_m[1] / 2, 0])[None])[0]
        init = init_box_from_click(result.measured_points, click, result.plane, normals=result.measured_normals)
        fitted = transform_points(alignment @ init.world_pose, box_corners(init.size_m))
        true = transform_points(box.world_pose, box_corners(box.size_m))
        assert np.linalg.norm(fitted[:, None] - true[None], axis=2).min(axis=1).max() < 0.008


def test_frames_without_depth_are_flagged_and_bridged():
    scan = simulate_tabletop_scan(frames=18, intrinsics=HALF_RES, missing_depth_frames=(8, 9), seed=1)
    result = reconstruct(scan.sequence)
    assert list(np.flatnonzero(~result.quality.tracked)) == [8, 9]
    assert sum("too little valid depth" in w for w in result.warnings) == 2
    assert any(w.startswith("frame 8 (sim/0008)") for w in result.warnings)
    # tracking resumes after the gap, and the predicted poses stay close to the truth
    ate, _ = absolute_trajectory_error(result.camera_to_world, scan.camera_to_world)
    assert ate < 0.02
    tracked_only, _ = absolute_trajectory_error(result.camera_to_world[result.quality.tracked],
                                               scan.camera_to_world[result.quality.tracked])
    assert tracked_only < 0.01


@pytest.mark.slow
def test_sim_eval_reports_the_engines_accuracy():
    from annotate.sim_eval import evaluate_sim_scan

    figures = evaluate_sim_scan(frames=10, boxes=3, seed=4, intrinsics=HALF_RES)
    assert figures["frames"] == 10 and figures["image"] == "320x240"
    assert figures["ate_mm"] < 5 and figures["corner_mm"] < 15 and figures["yaw_deg"] < 5
    assert all(isinstance(v, (int, float, str)) for v in figures.values())
