"""The saved trajectory: a project keeps the world frame its labels were made in."""

from __future__ import annotations

import numpy as np
import pytest

from annotate.reconstruct import reconstruct
from annotate.sim_scan import simulate_tabletop_scan
from annotate.trajectory_file import TRAJECTORY_FILE, load_trajectory, save_trajectory, with_saved_trajectory
from nocs_studio.errors import DataError
from nocs_studio.geometry import CAMERA_INTRINSICS


def test_a_tracked_trajectory_is_saved_and_reused(tmp_path):
    scan = simulate_tabletop_scan(frames=6, intrinsics=CAMERA_INTRINSICS.scaled(0.5), seed=2)
    tracked = reconstruct(scan.sequence)
    assert load_trajectory(tmp_path) is None
    save_trajectory(tmp_path, scan.sequence, tracked)
    saved = load_trajectory(tmp_path)
    np.testing.assert_array_equal(saved.camera_to_world, tracked.camera_to_world)
    np.testing.assert_array_equal(saved.fitness, tracked.quality.fitness)
    assert saved.pose_source == "odometry" and saved.frame_ids == tuple(scan.sequence.frame_ids)
    np.testing.assert_array_equal(saved.plane[0], tracked.plane.normal)
    # a later session fuses with the saved poses instead of tracking again
    again = reconstruct(with_saved_trajectory(scan.sequence, saved))
    assert again.pose_source == "sequence"
    np.testing.assert_array_equal(again.camera_to_world, tracked.camera_to_world)
    assert np.degrees(np.arccos(min(1.0, again.plane.normal @ tracked.plane.normal))) < 0.5


def test_bad_trajectory_files_are_clear_errors(tmp_path):
    scan = simulate_tabletop_scan(frames=3, intrinsics=CAMERA_INTRINSICS.scaled(0.25), with_poses=True)
    save_trajectory(tmp_path, scan.sequence, reconstruct(scan.sequence))
    saved = load_trajectory(tmp_path)
    other = simulate_tabletop_scan(frames=4, intrinsics=CAMERA_INTRINSICS.scaled(0.25)).sequence
    with pytest.raises(DataError, match="the trajectory is for 3 other frames"):
        with_saved_trajectory(other, saved)
    path = tmp_path / TRAJECTORY_FILE
    path.write_text(path.read_text()[:-40])
    with pytest.raises(DataError, match=r"trajectory.json: unreadable trajectory"):
        load_trajectory(tmp_path)
