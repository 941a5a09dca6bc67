"""Real RGB-D backgrounds (``generate --backgrounds``): resampling, gravity, placement, bad folders."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from nocs_studio.cli import main
from nocs_studio.errors import DataError
from nocs_studio.geometry import CAMERA_INTRINSICS, REAL275_INTRINSICS, backproject
from nocs_studio.io.camera_poses import read_camera_poses
from nocs_studio.io.dataset import open_nocs_dataset
from nocs_studio.synth.consistency import check_consistency
from nocs_studio.synth.generate import generate_dataset
from nocs_studio.synth.real_backgrounds import RealBackgroundFolder, estimate_up, resample_rgbd
from nocs_studio.synth.sequence import generate_sequence

SCALE = 0.25


@pytest.fixture(scope="module")
def real_scene(tmp_path_factory) -> Path:
    """A 'real' capture: our own sequence in the REAL275 layout (REAL275 camera, noisy depth)."""
    return generate_sequence(tmp_path_factory.mktemp("captured"), split="test", seed=5, frames=2, num_objects=1, scale=SCALE)


def _true_up(scene: Path, index: int) -> np.ndarray:
    camera_to_world = read_camera_poses(scene / "poses.txt")[index]
    return camera_to_world[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # world z up, in the camera frame


def test_resampling_keeps_the_geometry():
    source, target = REAL275_INTRINSICS.scaled(SCALE), CAMERA_INTRINSICS.scaled(SCALE)
    v, u = np.mgrid[0 : source.height, 0 : source.width]
    # a tilted plane z = 1 + 0.3 * y in front of the camera: depth from the ray through each pixel
    y_over_z = (v - source.cy) / source.fy
    depth = (1.0 / (1.0 - 0.3 * y_over_z)).astype(np.float32)
    rgb = np.zeros(depth.shape + (3,), np.uint8)
    _, resampled = resample_rgbd(rgb, depth, source, target)
    points, _ = backproject(resampled, target)
    assert len(points) > 0.9 * target.width * target.height
    np.testing.assert_allclose(points[:, 2], 1.0 + 0.3 * points[:, 1], atol=0.01)


def test_gravity_is_the_table_normal(real_scene):
    folder = RealBackgroundFolder(real_scene)
    rgb, depth, intrinsics = folder.frame(0)
    assert intrinsics == REAL275_INTRINSICS.scaled(SCALE)
    up = estimate_up(depth, intrinsics)
    assert np.degrees(np.arccos(np.clip(up @ _true_up(real_scene, 0), -1, 1))) < 3.0


def test_objects_rest_upright_on_the_real_table_and_labels_agree(real_scene, tmp_path):
    out = tmp_path / "out"
    generate_dataset(out, split="val", count=2, seed=1, scale=SCALE, backgrounds=real_scene, progress=False)
    dataset = open_nocs_dataset(out / "camera" / "val", gts_dir=out / "gts")
    up = _true_up(real_scene, 0)  # folder 0 uses background frame 0; intrinsics change, not orientation
    for index in range(2):
        ups = np.array([inst.pose.rotation[:, 1] for inst in dataset[index].gt.objects()])
        standing = np.abs(ups @ up) > 0.5  # a bottle or can may lie on its side
        assert standing.sum() >= 2 and np.degrees(np.arccos(np.clip(ups[standing] @ up, -1, 1))).max() < 3.0
    summary = check_consistency(out / "camera" / "val", out / "gts").summary()
    assert summary["rotation_deg"]["median"] < 1.0 and summary["translation_mm"]["median"] < 5.0
    # away from the objects the composed depth is the real frame's depth (no second dose of noise),
    # except the sensor's occlusion band that the inserted objects cast beside them
    folder = RealBackgroundFolder(real_scene)
    _, background_depth = resample_rgbd(*folder.frame(0)[:2], REAL275_INTRINSICS.scaled(SCALE), CAMERA_INTRINSICS.scaled(SCALE))
    frame = dataset[0]
    objects = np.any([inst.mask for inst in frame.gt.instances], axis=0)
    kept = ~objects & (frame.depth_m > 0)
    np.testing.assert_allclose(frame.depth_m[kept], background_depth[kept], atol=0.0006)
    banded = ~objects & (frame.depth_m == 0) & (background_depth > 0)
    assert banded.mean() < 0.02
    rows, cols = np.nonzero(banded)
    near = [np.any(objects[r, max(c - 12, 0) : c + 13]) for r, c in zip(rows, cols)]  # within the widest band (12 px here)
    assert all(near)


def test_plain_rgbd_folder_with_intrinsics(real_scene, tmp_path):
    folder = tmp_path / "captures"
    folder.mkdir()
    shutil.copy(real_scene / "0001_color.png", folder / "desk_color.png")
    shutil.copy(real_scene / "0001_depth.png", folder / "desk_depth.png")
    k = REAL275_INTRINSICS.scaled(SCALE)
    (folder / "intrinsics.json").write_text(json.dumps({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}))
    backgrounds = RealBackgroundFolder(folder)
    assert len(backgrounds) == 1 and backgrounds.name(0) == "desk"
    background = backgrounds.background(0, CAMERA_INTRINSICS.scaled(SCALE))
    assert background.measured and background.rgb.shape == (120, 160, 3)
    assert np.degrees(np.arccos(np.clip(background.up @ _true_up(real_scene, 1), -1, 1))) < 3.0


def test_unreadable_background_folders_are_one_line_errors_and_write_nothing(real_scene, tmp_path, capsys):
    with pytest.raises(DataError, match="not found"):
        RealBackgroundFolder(tmp_path / "nope")
    lonely = tmp_path / "lonely"
    lonely.mkdir()
    shutil.copy(real_scene / "0000_color.png", lonely / "a_color.png")
    with pytest.raises(DataError, match="no frames"):
        RealBackgroundFolder(lonely)
    shutil.copy(real_scene / "0000_depth.png", lonely / "a_depth.png")
    with pytest.raises(DataError, match="missing intrinsics"):
        RealBackgroundFolder(lonely)
    (lonely / "intrinsics.txt").write_text("577.5 577.5\n")
    (lonely / "a_color.png").write_bytes(b"not a png")
    for bad in (lonely, tmp_path / "nope"):
        assert main(["generate", str(tmp_path / "out"), "--count", "1", "--scale", "0.25", "--backgrounds", str(bad)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(bad) in err[0], err
    assert not (tmp_path / "out").exists()
