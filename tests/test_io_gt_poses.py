"""GT poses fitted from coord + depth recover the pose a frame was rendered with."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from nocs_studio.geometry import CAMERA_INTRINSICS, REAL275_INTRINSICS, rotation_angle_deg
from nocs_studio.io.gt_pickles import read_gt_pickle
from nocs_studio.io.gt_poses import write_gt_poses
from nocs_studio.io.meta import MetaLine
from nocs_studio.io.nocs_files import read_mask
from nocs_studio.io.obj_models import write_bbox_extents

from test_io_dataset import SCALE, RenderedBox, box_pose, camera_boxes, real_boxes, write_box_frame



def _assert_pose_close(rt: np.ndarray, expected) -> None:
    scale = np.cbrt(np.linalg.det(rt[:3, :3]))
    assert rotation_angle_deg(rt[:3, :3] / scale, expected.rotation) < 1.0
    assert np.linalg.norm(rt[:3, 3] - expected.translation) < 0.005
    assert scale == pytest.approx(expected.scale, rel=0.02)
    np.testing.assert_array_equal(rt[3], [0, 0, 0, 1])


def _camera_split(tmp_path, *, with_tiny_instance: bool = False):
    boxes = camera_boxes()
    if with_tiny_instance:  # a far-away can of 2 pixels: its fit must fail, not become identity
        boxes.append(RenderedBox(MetaLine(3, 4, "can", "02946921"),
                                 box_pose(4, axis=(0, 1, 0), angle=0.1, translation=(0.3, -0.2, 2.0), scale=0.1)))
    folder = tmp_path / "data/camera/val/00000"
    write_box_frame(folder, "0000", boxes, intrinsics=CAMERA_INTRINSICS.scaled(SCALE), composed_background_m=0.55)
    return tmp_path / "data/camera/val", boxes


def test_camera_gt_poses_recover_rendered_pose(tmp_path):
    split, boxes = _camera_split(tmp_path, with_tiny_instance=True)
    warnings: list[str] = []
    written = write_gt_poses(split, tmp_path / "gts", seed=0, warn=warnings.append)
    assert written == [tmp_path / "gts/val/results_val_00000_0000.pkl"]
    gt = read_gt_pickle(written[0])
    # The mug is fitted; the distractor (class 0) is not; the tiny can is reported and skipped.
    np.testing.assert_array_equal(gt.class_ids, [6])
    np.testing.assert_array_equal(gt.instance_ids, [1])
    np.testing.assert_array_equal(gt.handle_visibility, [1])
    ids = read_mask(split / "00000/0000_mask.png")
    assert 1 <= np.count_nonzero(ids == 3) < 4
    assert len(warnings) == 1 and "instance 3" in warnings[0] and "skipped" in warnings[0]
    mug = boxes[0].pose
    _assert_pose_close(gt.rts[0], mug)
    # Without obj_models the extents are the fitted ones: about the box's (all three faces seen).
    np.testing.assert_allclose(gt.scales[0], mug.extents, atol=0.06)
    rows, cols = np.nonzero(ids == 1)
    assert gt.bboxes[0].tolist() == [rows.min(), cols.min(), rows.max() + 1, cols.max() + 1]
    assert gt.image_path.endswith("camera/val/00000/0000")
    # Deterministic for a seed.
    again = write_gt_poses(split, tmp_path / "gts2", seed=0, warn=warnings.append)
    np.testing.assert_array_equal(read_gt_pickle(again[0]).rts, gt.rts)


def test_obj_models_extents_are_used_normalised(tmp_path):
    split, boxes = _camera_split(tmp_path)
    model_extents = np.array([0.05, 0.07, 0.05])  # any scale: normalised to ||scales|| = 1
    write_bbox_extents(tmp_path / "data/obj_models/val/03797390/mugmodel/bbox.txt", model_extents)
    gt = read_gt_pickle(write_gt_poses(split, tmp_path / "gts", warn=lambda _: None)[0])
    np.testing.assert_allclose(gt.scales[0], model_extents / np.linalg.norm(model_extents), atol=1e-9)
    _assert_pose_close(gt.rts[0], boxes[0].pose)


def test_real_scene_and_cli(tmp_path):
    folder = tmp_path / "real/test/scene_1"
    write_box_frame(folder, "0000", real_boxes(), intrinsics=REAL275_INTRINSICS.scaled(SCALE))
    proc = subprocess.run(
        [sys.executable, "-m", "nocs_studio.cli", "gt-poses", str(folder), "--out", str(tmp_path / "gts")],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    path = tmp_path / "gts/real_test/results_real_test_scene_1_0000.pkl"
    assert f"wrote {path}" in proc.stderr
    gt = read_gt_pickle(path)
    _assert_pose_close(gt.rts[0], real_boxes()[0].pose)
    bad = subprocess.run(
        [sys.executable, "-m", "nocs_studio.cli", "gt-poses", str(tmp_path / "nothing"), "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=120,
    )
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and "nothing: not found" in bad.stderr
