"""Opening NOCS data at every level of the public layout, and reading frames with their labels.

The frames are tiny (64x48, the presets scaled by 0.1) and hold boxes of known pose rendered by an
exact ray-box intersection, written with the project's own file writers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from nocs_studio.errors import DataError
from nocs_studio.frames import Frame, Sequence
from nocs_studio.geometry import (
    CAMERA_INTRINSICS,
    REAL275_INTRINSICS,
    Intrinsics,
    ObjectPose,
    rotation_from_axis_angle,
)
from nocs_studio.io.dataset import open_nocs_dataset, open_nocs_sequence
from nocs_studio.io.gt_pickles import FrameGroundTruth, write_gt_pickle
from nocs_studio.io.meta import MetaLine
from nocs_studio.io.nocs_files import (
    write_color,
    write_composed_depth,
    write_coord,
    write_depth,
    write_mask,
    write_meta,
)

SCALE = 0.1  # 64x48 images


@dataclass(frozen=True)
class RenderedBox:
    line: MetaLine
    pose: ObjectPose


def render_boxes(poses: list[ObjectPose], intrinsics: Intrinsics):
    """Exact depth (m), NOCS map and instance ids (1-based, 255 = background) of posed NOCS boxes.

    Per pixel ray X = lambda * d (d_z = 1, so depth = lambda) in each box's centred NOCS frame
    c = R^T (X - t) / s, intersected with the slab |c| <= extents / 2; the nearest box wins.
    """
    h, w = intrinsics.height, intrinsics.width
    v, u = np.mgrid[0:h, 0:w]
    rays = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones((h, w))], -1)
    depth = np.zeros((h, w))
    nocs = np.zeros((h, w, 3))
    ids = np.full((h, w), 255, dtype=np.uint8)
    for index, pose in enumerate(poses, start=1):
        a = rays @ pose.rotation / pose.scale  # R^T d / s, per pixel
        b = -(pose.rotation.T @ pose.translation) / pose.scale
        half = pose.extents / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-half - b) / a, (half - b) / a
        near = np.nanmax(np.minimum(t1, t2), axis=-1)
        far = np.nanmin(np.maximum(t1, t2), axis=-1)
        hit = (near <= far) & (near > 0) & ((depth == 0) | (near < depth))
        depth[hit] = near[hit]
        nocs[hit] = np.clip(a[hit] * near[hit, None] + b + 0.5, 0, 1)
        ids[hit] = index
    return depth, nocs, ids


def write_box_frame(
    folder: Path,
    prefix: str,
    boxes: list[RenderedBox],
    *,
    intrinsics: Intrinsics,
    composed_background_m: float | None = None,
) -> None:
    """Write colour, depth, mask, coord and meta (and a composed depth) of rendered boxes.

    Instance ids are the meta lines' ids; boxes are rendered in list order.
    """
    depth, nocs, order = render_boxes([b.pose for b in boxes], intrinsics)
    ids = np.full(order.shape, 255, dtype=np.uint8)
    for index, box in enumerate(boxes, start=1):
        ids[order == index] = box.line.instance_id
    rgb = np.zeros(depth.shape + (3,), dtype=np.uint8)
    rgb[ids != 255] = (200, 100, 50)
    write_color(folder / f"{prefix}_color.png", rgb)
    write_depth(folder / f"{prefix}_depth.png", depth)
    write_mask(folder / f"{prefix}_mask.png", ids)
    write_coord(folder / f"{prefix}_coord.png", nocs, ids != 255)
    write_meta(folder / f"{prefix}_meta.txt", [b.line for b in boxes])
    if composed_background_m is not None:
        composed = np.where(depth > 0, depth, composed_background_m)
        composed[0, 0] = 0  # one hole: stored as 32001
        write_composed_depth(folder / f"{prefix}_composed.png", composed)


def box_pose(class_id: int, *, axis, angle: float, translation, scale: float, extents=(0.5, 0.7, 0.5)) -> ObjectPose:
    extents = np.asarray(extents, dtype=np.float64)
    return ObjectPose(class_id, rotation_from_axis_angle(axis, angle), translation, scale,
                      extents / np.linalg.norm(extents))


def camera_boxes() -> list[RenderedBox]:
    return [
        RenderedBox(MetaLine(1, 6, "mugmodel", "03797390"),
                    box_pose(6, axis=(1, 1, 0), angle=0.6, translation=(-0.04, 0.0, 0.6), scale=0.25)),
        RenderedBox(MetaLine(2, 0, "chair", "03001627"),
                    box_pose(0, axis=(0, 1, 0), angle=0.3, translation=(0.12, 0.03, 0.7), scale=0.12)),
    ]


def real_boxes() -> list[RenderedBox]:
    return [RenderedBox(MetaLine(1, 1, "bottle_red_norm"),
                        box_pose(1, axis=(0, 1, 1), angle=-0.5, translation=(0.0, 0.02, 0.65), scale=0.3))]


@pytest.fixture()
def nocs_root(tmp_path) -> Path:
    """root/camera/val/00000/{0000,0001}, root/real/test/scene_{1,2}/0000."""
    root = tmp_path / "data"
    cam = CAMERA_INTRINSICS.scaled(SCALE)
    for prefix in ("0000", "0001"):
        write_box_frame(root / "camera/val/00000", prefix, camera_boxes(), intrinsics=cam, composed_background_m=1.5)
    real = REAL275_INTRINSICS.scaled(SCALE)
    for scene in ("scene_2", "scene_10"):
        write_box_frame(root / f"real/test/{scene}", "0000", real_boxes(), intrinsics=real)
    return root


def test_layouts_and_frame_ids(nocs_root):
    root = open_nocs_dataset(nocs_root)
    assert root.frame_ids == ["camera/val/00000/0000", "camera/val/00000/0001",
                              "real/test/scene_2/0000", "real/test/scene_10/0000"]
    assert root.intrinsics is None  # CAMERA and REAL mixed
    assert open_nocs_dataset(nocs_root / "camera").frame_ids == ["val/00000/0000", "val/00000/0001"]
    split = open_nocs_dataset(nocs_root / "camera/val")
    assert split.frame_ids == ["00000/0000", "00000/0001"]
    assert split.intrinsics == CAMERA_INTRINSICS
    folder = open_nocs_dataset(nocs_root / "camera/val/00000")
    assert folder.frame_ids == ["00000/0000", "00000/0001"] and len(folder) == 2
    real = open_nocs_dataset(nocs_root / "real/test")
    assert real.frame_ids == ["scene_2/0000", "scene_10/0000"]  # natural order
    assert real.intrinsics == REAL275_INTRINSICS
    assert open_nocs_dataset(nocs_root / "real/test/scene_10").frame_ids == ["scene_10/0000"]
    assert [r.gt_split for r in root.records] == ["val", "val", "real_test", "real_test"]


def test_camera_frame_contents(nocs_root):
    dataset = open_nocs_dataset(nocs_root / "camera/val")
    frame = dataset[0]
    assert isinstance(frame, Frame) and frame.frame_id == "00000/0000"
    assert frame.rgb.shape == (48, 64, 3) and frame.rgb.dtype == np.uint8
    assert frame.intrinsics == CAMERA_INTRINSICS.scaled(SCALE)
    depth, nocs, order = render_boxes([b.pose for b in camera_boxes()], CAMERA_INTRINSICS.scaled(SCALE))
    # The frame's depth is the composed one: background where no object, its hole reads 0.
    assert frame.depth_m[0, 0] == 0
    background = (order == 255)
    background[0, 0] = False
    np.testing.assert_allclose(frame.depth_m[background], 1.5)
    np.testing.assert_allclose(frame.depth_m[order != 255], depth[order != 255], atol=0.0006)
    # The object-only depth stays available.
    object_depth = dataset.object_depth(0)
    assert np.all(object_depth[order == 255] == 0)
    labels = frame.gt.instances
    assert [(i.instance_id, i.class_id, i.model_id) for i in labels] == [
        (1, 6, "03797390/mugmodel"), (2, 0, "03001627/chair")]
    assert [i.instance_id for i in frame.gt.objects()] == [1]
    np.testing.assert_array_equal(labels[0].mask, order == 1)
    np.testing.assert_allclose(labels[0].nocs[order == 1], nocs[order == 1], atol=0.5 / 255 + 1e-6)
    assert labels[0].pose is None  # no gts_dir


def test_real_scene_as_sequence(nocs_root):
    sequence = open_nocs_sequence(nocs_root / "real/test/scene_2")
    assert isinstance(sequence, Sequence) and sequence.frame_ids == ["scene_2/0000"]
    frame = sequence[0]
    assert frame.intrinsics == REAL275_INTRINSICS.scaled(SCALE)
    assert frame.gt.instances[0].model_id == "bottle_red_norm"
    dataset = open_nocs_dataset(nocs_root / "real/test")
    assert dataset.folders() == ["scene_2", "scene_10"]
    assert dataset.sequence("scene_10").frame_ids == ["scene_10/0000"]
    with pytest.raises(DataError, match="2 frame folders"):
        open_nocs_sequence(nocs_root / "real/test")


def test_sequence_camera_poses_from_poses_txt(nocs_root):
    from nocs_studio.io.camera_poses import read_camera_poses, write_camera_poses

    scene = nocs_root / "real/test/scene_2"
    write_box_frame(scene, "0001", real_boxes(), intrinsics=REAL275_INTRINSICS.scaled(SCALE))
    assert open_nocs_sequence(scene).camera_to_world is None  # no poses.txt
    poses = np.stack([np.eye(4)] * 3)
    poses[:, :3, 3] = [[0.0, 0.0, 0.0], [0.1, 0.2, 0.3], [1.0, 2.0, 3.0]]
    poses[1, :3, :3] = rotation_from_axis_angle((0, 0, 1), 0.25)
    write_camera_poses(scene / "poses.txt", poses)
    np.testing.assert_array_equal(read_camera_poses(scene / "poses.txt"), poses)  # full precision
    np.testing.assert_array_equal(open_nocs_sequence(scene).camera_to_world, poses[:2])  # line k: frame k
    write_camera_poses(scene / "poses.txt", poses[:1])
    with pytest.raises(DataError, match="holds 1 poses, but the folder has frame 0001"):
        open_nocs_sequence(scene)
    (scene / "poses.txt").write_text("\n".join(" ".join(repr(float(v)) for v in row) for pose in poses[:2] for row in pose) + "\n")
    np.testing.assert_array_equal(open_nocs_sequence(scene).camera_to_world, poses[:2])  # 4 lines of 4 per pose
    (scene / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n1 2 3\n")
    with pytest.raises(DataError, match="line 2: expected 16 numbers"):
        open_nocs_sequence(scene)


def _gt_for(boxes: list[RenderedBox], *, with_ids: bool) -> FrameGroundTruth:
    objects = [b for b in boxes if b.line.class_id > 0]
    return FrameGroundTruth(
        class_ids=np.array([b.line.class_id for b in objects]),
        rts=np.stack([b.pose.rt for b in objects]),
        scales=np.stack([b.pose.extents for b in objects]),
        handle_visibility=np.array([0] * len(objects)),
        bboxes=np.zeros((len(objects), 4)),
        instance_ids=np.array([b.line.instance_id for b in objects]) if with_ids else None,
    )


@pytest.mark.parametrize("with_ids", [True, False])
def test_gt_poses_attached_from_gts_dir(nocs_root, with_ids):
    gts = nocs_root / "gts"
    write_gt_pickle(gts / "val" / "results_val_00000_0001.pkl", _gt_for(camera_boxes(), with_ids=with_ids))
    dataset = open_nocs_dataset(nocs_root / "camera/val", gts_dir=gts)
    assert dataset[0].gt.instances[0].pose is None  # frame 0000 has no GT file
    mug, distractor = dataset[1].gt.instances
    expected = camera_boxes()[0].pose
    np.testing.assert_allclose(mug.pose.rt, expected.rt, atol=1e-12)
    assert mug.pose.handle_visible is False
    assert distractor.pose is None


def test_mismatched_gt_attaches_nothing(nocs_root):
    gts = nocs_root / "gts"
    gt = _gt_for(camera_boxes(), with_ids=False)
    write_gt_pickle(gts / "val" / "results_val_00000_0000.pkl",
                    FrameGroundTruth(np.array([2]), gt.rts, gt.scales, gt.handle_visibility, gt.bboxes))
    dataset = open_nocs_dataset(nocs_root / "camera/val", gts_dir=gts)
    assert all(i.pose is None for i in dataset[0].gt.instances)


def test_corrupt_frame_names_its_file(nocs_root):
    dataset = open_nocs_dataset(nocs_root / "camera/val")
    coord = nocs_root / "camera/val/00000/0001_coord.png"
    coord.write_bytes(coord.read_bytes()[:50])
    dataset[0]  # the other frame still reads
    with pytest.raises(DataError, match="not a readable image") as info:
        dataset[1]
    assert str(coord) in str(info.value)
    (nocs_root / "camera/val/00000/0000_mask.png").unlink()
    with pytest.raises(DataError, match="0000_mask.png: file not found"):
        dataset[0]


def test_mis_sized_file(nocs_root):
    depth = nocs_root / "real/test/scene_2/0000_depth.png"
    write_depth(depth, np.ones((10, 10)))
    with pytest.raises(DataError, match="image is 10x10, but the colour image is 64x48") as info:
        open_nocs_dataset(nocs_root / "real/test")[0]
    assert str(depth) in str(info.value)


def test_nothing_found_and_missing(tmp_path):
    (tmp_path / "empty" / "sub").mkdir(parents=True)
    with pytest.raises(DataError, match="no NOCS frames found under") as info:
        open_nocs_dataset(tmp_path / "empty")
    assert "camera/{train,val}" in str(info.value)
    with pytest.raises(DataError, match="not found"):
        open_nocs_dataset(tmp_path / "nope")


def test_unusual_image_size_and_explicit_intrinsics(tmp_path):
    folder = tmp_path / "scene_1"
    write_box_frame(folder, "0000", real_boxes(), intrinsics=Intrinsics(50.0, 50.0, 24.5, 24.5, 50, 50))
    with pytest.raises(DataError, match="image is 50x50"):
        open_nocs_dataset(folder)[0]
    custom = Intrinsics(500.0, 500.0, 249.5, 249.5, 500, 500)
    frame = open_nocs_dataset(folder, intrinsics=custom)[0]
    assert frame.intrinsics == custom.scaled(0.1)


def test_find_gts_dir_from_any_level_of_a_dataset(tiny_camera_dataset, tmp_path):
    from nocs_studio.io.dataset import find_gts_dir

    gts = tiny_camera_dataset / "gts"
    for level in (tiny_camera_dataset, tiny_camera_dataset / "camera" / "val", tiny_camera_dataset / "camera" / "val" / "00000"):
        assert find_gts_dir(level) == gts
    assert find_gts_dir(tiny_camera_dataset / "camera" / "val" / "00000" / "0000_color.png") is None  # not a folder
    assert find_gts_dir(tmp_path) is None  # no dataset around it
