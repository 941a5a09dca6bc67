"""Real-looking training data: clutter-like distractors, shipped photographs, depth holes and bands,
RGB-D background folders, and the training's photometric augmentation."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nocs_studio.categories import CAN
from nocs_studio.geometry import CAMERA_INTRINSICS, REAL275_INTRINSICS
from nocs_studio.synth.compose import FrameRecipe, draw_shapes
from nocs_studio.synth.materials import Finish
from nocs_studio.synth.photos import PHOTOS, mirrored, photo_folder, photo_linear, sample_photo
from nocs_studio.synth.sensor_noise import DepthNoise, coherent_field, noisy_depth, occlusion_shadow, surface_dropout
from nocs_studio.synth.shapes import DIAGONAL_RANGES_M, DISTRACTOR_KINDS, make_shape
from nocs_studio.synth.shapes.distractors import DISTRACTOR_BUILDERS
from nocs_studio.synth.shapes.instance import canonicalise
from nocs_studio.synth.textures import MARKER_CELLS, dots, markers, planar_coordinates
from nocs_studio.train.augment import Photometric, jpeg_roundtrip, photometric_augment

NEW_KINDS = ("board", "monitor", "printed_box", "drill", "toy", "canister", "marker", "arm")


def _build(kind: str, n: int):
    return canonicalise(DISTRACTOR_BUILDERS[kind](np.random.default_rng([11, n])), class_id=0, instance_id=n, name=kind, split="train")


def _part_bounds(shape, part: str) -> tuple[np.ndarray, np.ndarray]:
    """Metric (lo, hi) of the vertices of ``part``'s faces."""
    faces = np.asarray(shape.mesh.faces)[shape.part_faces(part)]
    vertices = shape.metric_vertices()[np.unique(faces)]
    return vertices.min(axis=0), vertices.max(axis=0)


@pytest.mark.parametrize("kind", NEW_KINDS)
def test_clutter_distractors_are_closed_sized_and_shaped_like_what_they_imitate(kind):
    low, high = DIAGONAL_RANGES_M[0]
    for n in range(8):
        shape = _build(kind, n)
        assert shape.mesh.is_watertight and low <= shape.scale_m <= high, (kind, n, shape.scale_m)
        for component in shape.mesh.split(only_watertight=False):
            assert component.is_volume and component.volume > 0
        size = shape.scale_m * shape.extents  # metres: x, y (up), z
        if kind == "monitor":  # a thin slab standing on its foot, the screen on the front face
            bezel_lo, bezel_hi = _part_bounds(shape, "bezel")
            screen_lo, screen_hi = _part_bounds(shape, "screen")
            assert bezel_hi[2] - bezel_lo[2] < 0.15 * (bezel_hi[0] - bezel_lo[0])
            assert screen_hi[2] > bezel_hi[2] and screen_hi[0] - screen_lo[0] < bezel_hi[0] - bezel_lo[0]
            assert bezel_lo[1] > shape.metric_vertices()[:, 1].min() + 0.03  # raised above the desk
        if kind == "marker":  # a pen lying along x
            assert size[0] > 4 * size[1] and size[0] > 4 * size[2]
        if kind == "canister":  # taller than most cans and with no neck: the lid is the widest part
            lid_lo, lid_hi = _part_bounds(shape, "lid")
            wall_lo, wall_hi = _part_bounds(shape, "canister")
            assert size[1] >= 0.15 and lid_hi[0] - lid_lo[0] >= wall_hi[0] - wall_lo[0] - 1e-9
        if kind == "drill":  # the motor housing on top, the battery at the bottom
            assert _part_bounds(shape, "housing")[0][1] > _part_bounds(shape, "battery")[1][1]
        if kind == "arm":  # standing tall on its base, the gripper above the table
            floor = shape.metric_vertices()[:, 1].min()
            assert size[1] > 0.15 and _part_bounds(shape, "gripper")[0][1] > floor + 0.01


def test_every_distractor_kind_is_drawn_and_frames_get_the_recipes_share():
    kinds = {make_shape(0, i).name for i in range(400)}
    assert kinds == set(DISTRACTOR_KINDS)
    recipe = FrameRecipe()
    for seed in range(40):
        shapes = draw_shapes("train", np.random.default_rng(seed), recipe)
        objects = sum(s.class_id > 0 for s in shapes)
        distractors = sum(s.class_id == 0 for s in shapes)
        assert recipe.objects[0] <= objects <= recipe.objects[1]
        assert max(recipe.distractors[0], recipe.min_total - objects) <= distractors <= recipe.distractors[1]


def test_dot_and_marker_prints_lie_on_the_faces_planes():
    f = 10.0
    centres = np.array([[0.05, 0.3, 0.05], [0.15, 0.9, 0.25]])  # cell centres on a +y face
    corners = np.array([[0.0, 0.3, 0.0], [0.1, 0.9, 0.2]])
    up = np.array([[0.0, 1.0, 0.0]] * 2)
    np.testing.assert_array_equal(dots(centres, f, normals=up), [1.0, 1.0])
    np.testing.assert_array_equal(dots(corners, f, normals=up), [0.0, 0.0])
    # on an x face the print uses (z, y)
    side = np.array([[-1.0, 0.0, 0.0]] * 2)
    np.testing.assert_array_equal(dots(np.array([[0.7, 0.05, 0.05], [0.1, 0.15, 0.35]]), f, normals=side), [1.0, 1.0])
    np.testing.assert_array_equal(dots(np.array([[0.75, 0.0, 0.05], [0.15, 0.15, 0.3]]), f, normals=side), [0.0, 0.0])
    u, v = planar_coordinates(np.array([[1.0, 2.0, 3.0]] * 3), np.array([[1.0, 0, 0], [0, -1.0, 0], [0.1, 0.2, 0.9]]))
    np.testing.assert_array_equal(u, [3.0, 1.0, 1.0])
    np.testing.assert_array_equal(v, [2.0, 3.0, 2.0])
    # a marker tile: white margin, black border, random bits inside, different per tile
    cell = 1.0 / (f * MARKER_CELLS)
    ring = np.array([[(i + 0.5) * cell, 0.0, 0.5 * cell] for i in range(MARKER_CELLS)])
    np.testing.assert_array_equal(markers(ring, f), [0.0] * MARKER_CELLS)  # the margin row
    second = ring + [0.0, 0.0, cell]
    np.testing.assert_array_equal(markers(second, f), [0.0] + [1.0] * (MARKER_CELLS - 2) + [0.0])  # the border row
    bits = np.array([[(i + 0.5) * cell + t / f, 0.0, (j + 0.5) * cell] for t in range(6) for i in range(2, 6) for j in range(2, 6)])
    values = markers(bits, f, seed=3).reshape(6, 16)
    assert 0.2 < values.mean() < 0.8 and len({tuple(row) for row in values}) == 6


def test_photos_ship_in_the_wheel_and_load_without_importing_scikit_image():
    folder = photo_folder()
    assert all((folder / p.file).is_file() and ("public domain" in p.licence or "CC0" in p.licence) for p in PHOTOS)
    code = ("import sys; from nocs_studio.synth.photos import photo_linear; photo_linear('coffee', 64); "
            "assert 'skimage' not in sys.modules and 'pooch' not in sys.modules; print('ok')")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "ok"
    image = photo_linear("coffee", 300)
    assert image.shape == (200, 300, 3) and image.dtype == np.float32 and not image.flags.writeable
    assert 0.0 <= image.min() and image.max() <= 1.0 and image.std() > 0.05
    grey = photo_linear("brick", 64)
    np.testing.assert_array_equal(grey[..., 0], grey[..., 2])


def test_photo_sampling_tiles_mirrored_and_finishes_print_the_photo():
    np.testing.assert_array_equal(mirrored(np.array([0.2, 3.7, 4.2, 7.9, 8.1, -0.5]), 4), [0, 3, 3, 0, 0, 0])
    image = photo_linear("astronaut", 32)
    h, w = image.shape[:2]
    # the pixel centre (col 5, row 7), in image widths; and its mirror image one tile to the right
    np.testing.assert_array_equal(sample_photo(image, np.array([5.5 / w]), np.array([7.5 / w])), image[7:8, 5])
    np.testing.assert_array_equal(sample_photo(image, np.array([1 + 5.5 / w]), np.array([7.5 / w])), image[7:8, w - 6])
    # a poster finish (seed 0: the photo's corner at the origin): a point on a +z face at
    # (x, y) shows column x * f * w and row -y * f * w
    finish = Finish((0.5, 1.0, 1.0), pattern="photo", frequency=2.0, photo="astronaut", photo_size=32)
    point = np.array([[5.5 / (2 * w), -7.5 / (2 * w), 0.0]])
    np.testing.assert_allclose(finish.albedo(point, np.array([[0.0, 0.0, 1.0]])), image[7:8, 5] * [0.5, 1.0, 1.0], rtol=1e-6)
    # wrapped around the y axis: the angle times the radius is the column
    wrap = Finish((1.0, 1.0, 1.0), pattern="photo_wrap", frequency=1.0, photo="astronaut", photo_size=32)
    r, angle = 0.25, 0.3
    on_can = np.array([[0.5 + r * np.sin(angle), 0.1, 0.5 + r * np.cos(angle)]])
    np.testing.assert_allclose(wrap.albedo(on_can), sample_photo(image, np.array([angle * r]), np.array([-0.1])), rtol=1e-6)


def test_can_labels_and_box_prints_use_photographs():
    from nocs_studio.synth.materials import sample_material

    can_prints = [f for i in range(40) for f in sample_material(make_shape(CAN, i), np.random.default_rng(i)).finishes]
    assert any(f.pattern == "photo_wrap" and f.photo for f in can_prints)
    box = next(make_shape(0, i) for i in range(400) if make_shape(0, i).name == "printed_box" and "printed" in make_shape(0, i).part_names)
    finish = sample_material(box, np.random.default_rng(0)).finishes[box.part_names.index("printed")]
    assert finish.pattern == "photo" and finish.photo in {p.name for p in PHOTOS}


def test_dark_and_glossy_surfaces_lose_depth():
    normals = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0], [0.0, 0.0, -1.0], [0.0, -np.sin(1.0), -np.cos(1.0)]])
    points = np.array([[0.0, 0.0, 1.0]] * 4)
    albedo = np.array([[0.0, 0.0, 0.0], [0.6, 0.6, 0.6], [0.6, 0.6, 0.6], [0.6, 0.6, 0.6]])
    specular = np.array([0.0, 0.0, 1.0, 1.0])
    # black matte: 0.6; white matte: 0; glossy facing the sensor: 0.7; glossy at 57 degrees: 0
    np.testing.assert_allclose(surface_dropout(albedo, specular, normals, points), [0.6, 0.0, 0.7, 0.0], atol=1e-12)


def test_occlusion_band_is_as_wide_as_the_disparity_step():
    depth = np.full((4, 100), 1.0, np.float32)
    depth[:, 40:60] = 0.5  # a box in front of a wall: disparities 5 and 10 px at fx 100, 5 cm
    right = occlusion_shadow(depth, 100.0, 0.05)
    assert set(np.flatnonzero(right[0])) == set(range(0, 5)) | set(range(35, 40))  # left of the box, the left border
    left = occlusion_shadow(depth, 100.0, 0.05, partner_right=False)
    assert set(np.flatnonzero(left[0])) == set(range(60, 65)) | set(range(95, 100))
    depth[:, 70] = 0.0
    assert not occlusion_shadow(depth, 100.0, 0.05)[:, 70].any()  # missing depth stays missing, not "shadowed"


def test_holes_come_in_patches_with_the_asked_chance():
    clean = np.full((240, 320), 0.8, np.float32)
    noise = DepthNoise(random_dropout=0.0, edge_dropout=0.0)
    chance = np.zeros_like(clean)
    chance[:, :160] = 0.3
    chance[:40, 160:] = 1.0
    noisy = noisy_depth(clean, np.random.default_rng(4), holes=chance, noise=noise)
    lost = noisy == 0
    assert lost[40:, 160:].sum() == 0 and lost[:40, 160:].all()
    share = lost[:, :160].mean()
    assert 0.22 < share < 0.38
    together = (lost[:, :159] & lost[:, 1:160]).sum() / lost[:, :159].sum()  # a lost pixel's right neighbour
    assert together > 0.7  # patches: far above the 0.3 of independent pixels
    field = coherent_field(np.random.default_rng(5), (480, 640), 3.0)
    assert abs(field.mean()) < 0.05 and abs(field.std() - 1.0) < 0.05
    # no holes asked: the same draws and result as before holes existed
    np.testing.assert_array_equal(noisy_depth(clean, np.random.default_rng(6), noise=noise),
                                  noisy_depth(clean, np.random.default_rng(6), holes=np.zeros_like(clean), noise=noise))


@pytest.fixture(scope="module")
def rgbd_folder(tmp_path_factory) -> tuple[Path, np.ndarray]:
    """A RealSense-style folder (color/ + depth/ + intrinsics.json) from our own REAL275-layout sequence,
    and the true gravity-up of its frames in the camera frame."""
    from nocs_studio.io.camera_poses import read_camera_poses
    from nocs_studio.synth.sequence import generate_sequence

    scene = generate_sequence(tmp_path_factory.mktemp("captured"), split="test", seed=5, frames=2, num_objects=1, scale=0.25)
    folder = tmp_path_factory.mktemp("rgbd")
    (folder / "color").mkdir()
    (folder / "depth").mkdir()
    for i in range(2):
        shutil.copy(scene / f"{i:04d}_color.png", folder / "color" / f"{i:03d}.png")
        shutil.copy(scene / f"{i:04d}_depth.png", folder / "depth" / f"{i:03d}.png")
    k = REAL275_INTRINSICS.scaled(0.25)
    (folder / "intrinsics.json").write_text(json.dumps({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}))
    up = read_camera_poses(scene / "poses.txt")[0][:3, :3].T @ np.array([0.0, 0.0, 1.0])
    return folder, up


def test_color_and_depth_subfolders_work_as_backgrounds(rgbd_folder, tmp_path):
    from nocs_studio.io.dataset import open_nocs_dataset
    from nocs_studio.synth.generate import generate_dataset
    from nocs_studio.synth.real_backgrounds import RealBackgroundFolder

    folder, true_up = rgbd_folder
    backgrounds = RealBackgroundFolder(folder)
    assert len(backgrounds) == 2 and backgrounds.name(1) == "001"
    background = backgrounds.background(0, CAMERA_INTRINSICS.scaled(0.25))
    assert background.measured and np.degrees(np.arccos(np.clip(background.up @ true_up, -1, 1))) < 3.0
    out = tmp_path / "out"
    generate_dataset(out, split="val", count=2, seed=1, scale=0.25, backgrounds=folder, progress=False)
    dataset = open_nocs_dataset(out / "camera" / "val", gts_dir=out / "gts")
    frame = dataset[0]
    ups = np.array([inst.pose.rotation[:, 1] for inst in frame.gt.objects()])
    assert (np.abs(ups @ true_up) > 0.998).sum() >= 2  # upright on the real table
    settings = json.loads((out / "camera" / "val" / "generate.json").read_text())
    assert settings["version"] == 5 and len(settings["photos"]) == 64 and settings["backgrounds"]["frames"] == 2


def test_photometric_augmentation_is_seeded_and_does_what_each_part_says():
    rng = np.random.default_rng(0)
    image = rng.integers(40, 216, size=(60, 80, 3)).astype(np.uint8)
    a = photometric_augment(image, np.random.default_rng(7))
    np.testing.assert_array_equal(a, photometric_augment(image, np.random.default_rng(7)))
    off = Photometric(white_balance=(0.0, 0.15), exposure=(0.0, 0.7), blur=(0.0, (0.5, 1.0)), motion=(0.0, (3, 5)),
                      noise=(0.0, (0.01, 0.02)), jpeg=(0.0, (30, 90)))
    np.testing.assert_array_equal(photometric_augment(image, np.random.default_rng(7), settings=off), image)
    grey = np.full((50, 50, 3), 100, np.uint8)
    balanced = photometric_augment(grey, np.random.default_rng(1), settings=Photometric(**{**off.__dict__, "white_balance": (1.0, 0.15)}))
    means = balanced.reshape(-1, 3).mean(axis=0)
    assert abs(means.mean() - 100.0) < 1.0 and np.ptp(means) > 2  # a colour cast, the brightness kept
    noisy = photometric_augment(grey, np.random.default_rng(2), settings=Photometric(**{**off.__dict__, "noise": (1.0, (0.02, 0.02))}))
    expected = 0.02 * 255 * np.sqrt(0.5 + 0.5 * 100 / 255)
    assert abs((noisy.astype(float) - 100).std() / expected - 1.0) < 0.05
    dot = np.zeros((21, 21, 3), np.uint8)
    dot[10, 10] = 255
    streak = photometric_augment(dot, np.random.default_rng(3), settings=Photometric(**{**off.__dict__, "motion": (1.0, (7, 7))}))
    lit = np.argwhere(streak[..., 0] > 0)
    assert len(lit) == 7 and np.ptp(lit, axis=0).max() == 6  # a 7-pixel line
    q = 30
    jpeg = photometric_augment(image, np.random.default_rng(4), settings=Photometric(**{**off.__dict__, "jpeg": (1.0, (q, q))}))
    np.testing.assert_array_equal(jpeg, jpeg_roundtrip(image, q))
    assert not np.array_equal(jpeg, image)


def test_cpu_preset_trains_with_photometric_augmentation_old_configs_without(tiny_camera_dataset):
    import torch

    from nocs_studio.train.config import SourceSpec, Stage, TrainConfig, train_config
    from nocs_studio.train.data import MixedSources

    assert train_config("cpu").photometric and not train_config("paper").photometric
    saved = TrainConfig(stages=(Stage("all", 0.01, 1),)).to_dict()
    del saved["photometric"]  # a checkpoint written before the switch existed
    assert TrainConfig.from_dict(saved).photometric is False
    base = TrainConfig(stages=(Stage("all", 0.01, 1),), sources=(SourceSpec(str(tiny_camera_dataset)),))
    plain, camera_like = MixedSources(base), MixedSources(base.replace(photometric=True))
    changed = 0
    for index in range(6):
        (image, target), (image2, target2) = plain[index], camera_like[index]
        assert torch.equal(target["masks"], target2["masks"]) and torch.equal(target["nocs"], target2["nocs"])
        changed += not torch.equal(image, image2)
    assert changed >= 4
