"""obj_models extents files and GT pickles in the public gts layout."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from nocs_studio.errors import DataError
from nocs_studio.geometry import ObjectPose, rotation_about_y
from nocs_studio.io.gt_pickles import (
    FrameGroundTruth,
    find_gt_pickle,
    gt_pickle_name,
    gt_split_name,
    read_gt_pickle,
    write_gt_pickle,
)
from nocs_studio.io.meta import MetaLine
from nocs_studio.io.obj_models import (
    find_model_extents,
    model_extents_path,
    read_bbox_extents,
    read_real_extents,
    write_bbox_extents,
    write_real_extents,
)


def test_bbox_txt_extents_are_max_minus_min(tmp_path):
    path = tmp_path / "bbox.txt"
    path.write_text("0.25 0.5 0.125\n-0.25 -0.25 -0.125\n")
    np.testing.assert_allclose(read_bbox_extents(path), [0.5, 0.75, 0.25])
    write_bbox_extents(path, [0.3, 0.4, 1.2])
    assert path.read_text() == "0.15 0.2 0.6\n-0.15 -0.2 -0.6\n"
    np.testing.assert_allclose(read_bbox_extents(path), [0.3, 0.4, 1.2])


def test_real_extents_file(tmp_path):
    path = tmp_path / "mug_brown_starbucks_norm.txt"
    path.write_text("0.083 0.094\n0.126\n")  # whitespace layout does not matter
    np.testing.assert_allclose(read_real_extents(path), [0.083, 0.094, 0.126])
    write_real_extents(path, [0.1, 0.2, 0.3])
    assert path.read_text() == "0.1 0.2 0.3\n"


@pytest.mark.parametrize(
    ("text", "problem"),
    [("1 2 3\n", "two rows"), ("0 0 0\n1 1 1\n", "max corner"), ("a b c\n1 1 1\n", "expected numbers")],
)
def test_bad_bbox_files(tmp_path, text, problem):
    path = tmp_path / "bbox.txt"
    path.write_text(text)
    with pytest.raises(DataError, match=problem):
        read_bbox_extents(path)


def test_model_lookup_camera_and_real(tmp_path):
    camera_line = MetaLine(1, 6, "abc", "03797390")
    real_line = MetaLine(2, 1, "bottle_red_stanford_norm")
    assert model_extents_path(tmp_path, camera_line, split="val") == tmp_path / "val/03797390/abc/bbox.txt"
    assert model_extents_path(tmp_path, real_line, split="test") == tmp_path / "real_test/bottle_red_stanford_norm.txt"
    assert find_model_extents(tmp_path, camera_line, split="val") is None
    write_bbox_extents(tmp_path / "val/03797390/abc/bbox.txt", [3.0, 0.0, 4.0])
    write_real_extents(tmp_path / "real_test/bottle_red_stanford_norm.txt", [0.02, 0.04, 0.04])
    np.testing.assert_allclose(find_model_extents(tmp_path, camera_line, split="val"), [0.6, 0.0, 0.8])
    np.testing.assert_allclose(find_model_extents(tmp_path, real_line, split="test"), [1 / 3, 2 / 3, 2 / 3])


def test_gt_names_follow_the_public_layout(tmp_path):
    assert gt_split_name(real=False, split="val") == "val"
    assert gt_split_name(real=True, split="test") == "real_test"
    assert gt_pickle_name("val", "00000", "0003") == "results_val_00000_0003.pkl"
    assert gt_pickle_name("real_test", "scene_1", "0000") == "results_real_test_scene_1_0000.pkl"
    target = tmp_path / "gts" / "real_test" / "results_real_test_scene_1_0000.pkl"
    target.parent.mkdir(parents=True)
    target.write_bytes(b"")
    assert find_gt_pickle(tmp_path / "gts", "real_test", "scene_1", "0000") == target
    assert find_gt_pickle(tmp_path / "gts" / "real_test", "real_test", "scene_1", "0000") == target
    assert find_gt_pickle(tmp_path / "gts", "real_test", "scene_1", "0001") is None


def _ground_truth() -> FrameGroundTruth:
    poses = [
        ObjectPose(1, rotation_about_y(0.3), [0.1, -0.05, 0.9], 0.21, [0.4, 0.8, 0.4] / np.linalg.norm([0.4, 0.8, 0.4])),
        ObjectPose(6, rotation_about_y(-1.2), [-0.2, 0.0, 1.1], 0.15, [0.6, 0.5, 0.62]),
    ]
    return FrameGroundTruth(
        class_ids=np.array([1, 6]),
        rts=np.stack([p.rt for p in poses]),
        scales=np.stack([p.extents for p in poses]),
        handle_visibility=np.array([1, 0]),
        bboxes=np.array([[1, 2, 10, 12], [5, 5, 9, 20]]),
        image_path="data/real/test/scene_1/0000",
        instance_ids=np.array([2, 5]),
    )


def test_gt_pickle_round_trip_and_poses(tmp_path):
    gt = _ground_truth()
    path = tmp_path / "real_test" / "results_real_test_scene_1_0000.pkl"
    write_gt_pickle(path, gt)
    raw = pickle.loads(path.read_bytes())
    assert {"gt_RTs", "gt_class_ids", "gt_scales", "gt_handle_visibility", "gt_bboxes", "image_path"} <= set(raw)
    back = read_gt_pickle(path)
    np.testing.assert_array_equal(back.class_ids, [1, 6])
    np.testing.assert_array_equal(back.rts, gt.rts)
    np.testing.assert_array_equal(back.instance_ids, [2, 5])
    np.testing.assert_array_equal(back.handle_visibility, [1, 0])
    pose = back.pose(1)
    assert pose.class_id == 6 and pose.handle_visible is False
    assert pose.scale == pytest.approx(0.15)
    np.testing.assert_allclose(pose.rotation, rotation_about_y(-1.2), atol=1e-12)


def test_public_style_gt_without_visibility_or_ids(tmp_path):
    gt = _ground_truth()
    path = tmp_path / "results_val_00000_0000.pkl"
    path.write_bytes(pickle.dumps({"gt_RTs": gt.rts, "gt_class_ids": gt.class_ids, "gt_scales": gt.scales}))
    back = read_gt_pickle(path)
    np.testing.assert_array_equal(back.handle_visibility, [1, 1])
    assert back.instance_ids is None and back.image_path == ""
    del_scales = tmp_path / "results_val_00000_0001.pkl"
    del_scales.write_bytes(pickle.dumps({"gt_RTs": gt.rts, "gt_class_ids": gt.class_ids}))
    with pytest.raises(DataError, match="gt_scales: missing field"):
        read_gt_pickle(del_scales)
