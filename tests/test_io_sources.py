"""The viewer's inputs: layout detection, RGB-D folders, results matching, and clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nocs_studio.cli import main
from nocs_studio.errors import DataError
from nocs_studio.geometry import Intrinsics
from nocs_studio.io.nocs_files import write_color, write_depth
from viewer.box_scene import write_box_scene
from viewer.predictions import ResultsPredictions, match_results_to_frames
from nocs_studio.io.rgbd_folder import RgbdFolderSource, read_intrinsics_file
from nocs_studio.io.sources import NocsDatasetSource, open_source

SMALL = Intrinsics(50.0, 50.0, 19.5, 14.5, 40, 30)


@pytest.fixture(scope="module")
def real_scene(tmp_path_factory):
    return write_box_scene(tmp_path_factory.mktemp("real"), frames=2)


def test_nocs_layout_is_detected_with_gt_poses(real_scene):
    source = open_source(real_scene.root, gts_dir=real_scene.gts_dir)
    assert isinstance(source, NocsDatasetSource)
    assert source.frame_ids == ["scene_1/0000", "scene_1/0001"]
    frame = source.load(1)
    poses = [inst.pose for inst in frame.gt.objects()]
    np.testing.assert_allclose(poses[0].rt, real_scene.poses[1][0].rt, atol=1e-9)


def test_rgbd_folder_with_color_depth_folders_and_poses(tmp_path):
    scene = write_box_scene(tmp_path, frames=3, layout="rgbd", intrinsics=SMALL)
    source = open_source(scene.root)
    assert isinstance(source, RgbdFolderSource)
    assert source.frame_ids == ["0000", "0001", "0002"]
    assert source.camera_to_world.shape == (3, 4, 4)
    frame = source.load(2)
    assert frame.intrinsics == SMALL and frame.rgb.shape == (30, 40, 3)
    # Depth of a floor pixel: the plane y = 0.16 seen through the bottom row's ray.
    v = 29
    assert frame.depth_m[v, 0] == pytest.approx(0.16 * 50.0 / (v - 14.5), abs=1e-3)


def test_rgbd_suffix_layout_natural_order_and_intrinsics_txt(tmp_path):
    rgb = np.zeros((6, 8, 3), np.uint8)
    for name in ("frame10", "frame2"):
        write_color(tmp_path / f"{name}_color.png", rgb)
        write_depth(tmp_path / f"{name}_depth.png", np.ones((6, 8)))
    (tmp_path / "intrinsics.txt").write_text("10 0 3.5\n0 11 2.5\n0 0 1\n")
    source = open_source(tmp_path)
    assert source.frame_ids == ["frame2", "frame10"]
    assert source.load(0).intrinsics == Intrinsics(10.0, 11.0, 3.5, 2.5, 8, 6)


def test_missing_intrinsics_and_empty_folders_are_clear_errors(tmp_path):
    (tmp_path / "color").mkdir()
    (tmp_path / "depth").mkdir()
    write_color(tmp_path / "color" / "a.png", np.zeros((4, 4, 3), np.uint8))
    write_depth(tmp_path / "depth" / "a.png", np.ones((4, 4)))
    with pytest.raises(DataError, match="missing intrinsics file"):
        open_source(tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataError, match="no frames found"):
        open_source(empty)
    (tmp_path / "intrinsics.json").write_text(json.dumps({"fx": 1}))
    with pytest.raises(DataError, match="intrinsics.json"):
        open_source(tmp_path)


def test_depth_of_another_size_fails_that_frame_only(tmp_path):
    for name, size in (("a", (4, 4)), ("b", (3, 5))):
        write_color(tmp_path / f"{name}_color.png", np.zeros((4, 4, 3), np.uint8))
        write_depth(tmp_path / f"{name}_depth.png", np.ones(size))
    (tmp_path / "intrinsics.json").write_text(json.dumps({"fx": 5, "fy": 5, "cx": 1.5, "cy": 1.5}))
    source = open_source(tmp_path)
    assert source.load(0).depth_m.shape == (4, 4)
    with pytest.raises(DataError, match=r"depth is 5x3, but the colour image is 4x4"):
        source.load(1)


def test_intrinsics_file_forms(tmp_path):
    path = tmp_path / "intrinsics.json"
    path.write_text(json.dumps({"K": [[7, 0, 1], [0, 8, 2], [0, 0, 1]]}))
    assert read_intrinsics_file(path, 4, 3) == Intrinsics(7.0, 8.0, 1.0, 2.0, 4, 3)
    text = tmp_path / "intrinsics.txt"
    text.write_text("1 2 3")
    with pytest.raises(DataError, match="four numbers"):
        read_intrinsics_file(text, 4, 3)


def test_results_match_frames_by_path_suffix(real_scene):
    predictions = ResultsPredictions(real_scene.results_dir, ["scene_1/0000", "scene_1/0001"])
    assert sorted(predictions.matched) == [0, 1] and predictions.unmatched == 0
    assert predictions.matched[1].image_path.endswith("scene_1/0001")
    # Two splits with the same folder names: only the full suffix decides.
    results = list(predictions.matched.values())
    frames = ["camera/train/scene_1/0000", "real/test/scene_1/0000", "real/test/scene_1/0001"]
    assert set(match_results_to_frames(results, frames)) == {1, 2}
    with pytest.raises(DataError, match="matches a frame"):
        ResultsPredictions(real_scene.results_dir, ["other/0007"])


def test_cli_view_reports_bad_input_in_one_line(tmp_path, capsys):
    assert main(["view", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not found" in err[0] and "Traceback" not in err[0]


def test_the_datasets_own_gts_folder_is_found(real_scene):
    # write_box_scene puts gts/ next to real/, as the public data and `nocs-studio generate` do.
    source = open_source(real_scene.root)
    assert source.dataset.gts_dir == real_scene.gts_dir
    assert all(inst.pose is not None for inst in source.load(0).gt.objects())
