"""Tiny RGB-D scenes of posed boxes with exact labels, for the viewer's tests, benchmark and demo data.

Each object is its NOCS box (norm-1 extents) posed in the camera frame; an analytic ray/box
intersection per pixel gives exact depth, instance ids and NOCS coordinates, over a floor plane
and a back wall. Written in the REAL275 layout (``real/test/scene_1``, GT pickles and results
pickles whose predictions are the GT perturbed by known amounts) or as a generic RGB-D folder
(``color/``, ``depth/``, ``intrinsics.json``, ``poses.txt``). No renderer is needed, so tests stay
fast and independent of the CAMERA engine.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nocs_studio.categories import CLASS_COLORS, CLASS_NAMES
from nocs_studio.geometry import REAL275_INTRINSICS, Intrinsics, ObjectPose, make_transform
from nocs_studio.geometry.transforms import rotation_from_axis_angle
from nocs_studio.io.gt_pickles import FrameGroundTruth, write_gt_pickle
from nocs_studio.io.meta import MetaLine
from nocs_studio.io.nocs_files import write_color, write_coord, write_depth, write_mask, write_meta
from nocs_studio.io.results import ImageResult, write_result

PRED_ROTATION_ERROR_DEG = 6.0
"""Every prediction is its GT rotated by this angle about the camera's x axis ..."""
PRED_SHIFT_M = np.array([0.02, 0.0, 0.0])
"""... and shifted by this (2 cm along x)."""

FLOOR_Y = 0.16
"""The floor plane y = 0.16 m (the camera orbits about a vertical axis, so it holds in every frame)."""
WALL_Z = 1.3

_OBJECTS = (  # class id, NOCS extents before normalising, translation (m; y is set by the floor), yaw (rad)
    (5, (1.0, 0.75, 0.9), (0.0, 0.06, 0.75), 0.4),   # laptop in the middle
    (6, (0.9, 0.8, 0.7), (-0.22, 0.1, 0.8), -0.6),   # mug on the left
    (1, (0.4, 1.0, 0.4), (0.21, 0.06, 0.7), 0.0),    # bottle on the right
)


@dataclass(frozen=True)
class BoxScene:
    """What ``write_box_scene`` wrote.

    Attributes:
        root: the folder to open (``real/test/scene_1`` or the RGB-D folder).
        results_dir: folder of ``results_*.pkl`` (REAL layout) or None.
        gts_dir: the ``gts`` folder (REAL layout) or None.
        poses: per frame, the GT ``ObjectPose`` of each object (camera frame).
        intrinsics: the camera of the images.
    """

    root: Path
    results_dir: Path | None
    gts_dir: Path | None
    poses: list[list[ObjectPose]]
    intrinsics: Intrinsics


def _camera_to_world(index: int) -> np.ndarray:
    """A small sideways camera sweep (looking at the objects) for frame ``index``."""
    angle = 0.03 * index
    rotation = rotation_from_axis_angle(np.array([0.0, 1.0, 0.0]), angle)
    centre = np.array([0.0, 0.1, 0.75])
    # Orbit about a vertical axis through the objects' centre.
    return make_transform(rotation, centre - rotation @ centre)


def _scene_poses(index: int) -> list[ObjectPose]:
    world_to_camera = np.linalg.inv(_camera_to_world(index))
    poses = []
    for class_id, extents, translation, yaw in _OBJECTS:
        extents = np.asarray(extents) / np.linalg.norm(extents)
        scale = 0.25 if class_id == 5 else 0.14
        # Rest the object on the floor (y is down): its centre half its metric height above it.
        translation = np.array([translation[0], FLOOR_Y - scale * extents[1] / 2.0, translation[2]])
        world = make_transform(rotation_from_axis_angle(np.array([0.0, 1.0, 0.0]), yaw), translation, scale)
        rt = world_to_camera @ world
        poses.append(ObjectPose.from_rt(class_id, rt, extents))
    return poses


def render_boxes(poses: list[ObjectPose], intrinsics: Intrinsics) -> tuple[np.ndarray, ...]:
    """Raycast posed NOCS boxes over a floor and a wall.

    Returns:
        ``(rgb, depth_m, instance_ids, nocs)``: uint8 (H, W, 3); float32 (H, W); int (H, W) with
        1-based object index (0 = background); float32 (H, W, 3) NOCS in [0, 1].
    """
    h, w = intrinsics.height, intrinsics.width
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones_like(u)], -1)
    floor_y, wall_z = FLOOR_Y, WALL_Z
    with np.errstate(divide="ignore", invalid="ignore"):
        floor = np.where(rays[..., 1] > 0, floor_y / rays[..., 1], np.inf)
    depth = np.minimum(floor, wall_z)
    checker = ((np.floor(u / 16) + np.floor(v / 16)) % 2)[..., None]
    rgb = np.where(depth[..., None] == wall_z, 150 + 30 * checker, 90 + 40 * checker) * np.ones(3)
    ids = np.zeros((h, w), dtype=np.int64)
    nocs = np.zeros((h, w, 3))
    for number, pose in enumerate(poses, start=1):
        # Ray p(z) = z * ray in the camera; in NOCS - 0.5 units: q(z) = R^T (z ray - t) / s.
        origin = -pose.rotation.T @ pose.translation / pose.scale
        direction = rays @ pose.rotation / pose.scale
        half = pose.extents / 2.0
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-half - origin) / direction
            t2 = (half - origin) / direction
        near = np.nanmax(np.minimum(t1, t2), axis=-1)
        far = np.nanmin(np.maximum(t1, t2), axis=-1)
        hit = (near <= far) & (near > 0) & (near < depth)
        depth = np.where(hit, near, depth)
        ids[hit] = number
        local = origin + near[hit, None] * direction[hit]
        nocs[hit] = np.clip(local + 0.5, 0.0, 1.0)
        # Shade by the face hit (largest normalised coordinate), in the class colour.
        face = np.argmax(np.abs(local) / half, axis=-1)
        shade = np.array([0.95, 0.75, 0.55])[face][:, None]
        rgb[hit] = np.asarray(CLASS_COLORS[pose.class_id]) * shade
    depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
    return np.clip(rgb, 0, 255).astype(np.uint8), depth, ids, nocs.astype(np.float32)


def _prediction(pose: ObjectPose) -> ObjectPose:
    tilt = rotation_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.deg2rad(PRED_ROTATION_ERROR_DEG))
    return ObjectPose(pose.class_id, tilt @ pose.rotation, pose.translation + PRED_SHIFT_M, pose.scale, pose.extents)


def write_box_scene(
    folder: str | Path,
    *,
    frames: int = 3,
    layout: str = "real",
    intrinsics: Intrinsics = REAL275_INTRINSICS.scaled(0.25),
    corrupt_frame: int | None = None,
) -> BoxScene:
    """Write a short sequence of posed boxes seen by a slowly orbiting camera.

    Args:
        folder: where to write (created).
        frames: number of frames.
        layout: ``"real"`` (REAL275 layout with GT and results pickles) or ``"rgbd"`` (generic
            RGB-D folder with ``intrinsics.json`` and ``poses.txt``).
        intrinsics: the camera; the default is REAL275's at 160x120.
        corrupt_frame: a frame whose colour PNG is overwritten with garbage (robustness tests).
    """
    folder = Path(folder)
    all_poses = []
    if layout == "real":
        root = folder / "real" / "test" / "scene_1"
        gts = folder / "gts"
        results = folder / "results"
    elif layout == "rgbd":
        root = folder
        gts = results = None
        (root / "color").mkdir(parents=True, exist_ok=True)
        (root / "depth").mkdir(parents=True, exist_ok=True)
        k = {"fx": intrinsics.fx, "fy": intrinsics.fy, "cx": intrinsics.cx, "cy": intrinsics.cy}
        (root / "intrinsics.json").write_text(json.dumps(k))
        poses_rows = [_camera_to_world(i).reshape(-1) for i in range(frames)]
        np.savetxt(root / "poses.txt", np.array(poses_rows))
    else:
        raise ValueError(f"unknown layout {layout!r} (expected 'real' or 'rgbd')")
    for index in range(frames):
        poses = _scene_poses(index)
        all_poses.append(poses)
        rgb, depth, ids, nocs = render_boxes(poses, intrinsics)
        name = f"{index:04d}"
        if layout == "rgbd":
            write_color(root / "color" / f"{name}.png", rgb)
            write_depth(root / "depth" / f"{name}.png", depth)
            continue
        write_color(root / f"{name}_color.png", rgb)
        write_depth(root / f"{name}_depth.png", depth)
        write_mask(root / f"{name}_mask.png", np.where(ids > 0, ids, 255))
        write_coord(root / f"{name}_coord.png", nocs, ids > 0)
        write_meta(root / f"{name}_meta.txt",
                   [MetaLine(i, p.class_id, f"{CLASS_NAMES[p.class_id]}_{i}") for i, p in enumerate(poses, 1)])
        gt_rts = np.stack([p.rt for p in poses])
        gt_scales = np.stack([p.extents for p in poses])
        class_ids = np.array([p.class_id for p in poses])
        write_gt_pickle(gts / "real_test" / f"results_real_test_scene_1_{name}.pkl", FrameGroundTruth(
            class_ids=class_ids, rts=gt_rts, scales=gt_scales, handle_visibility=np.ones(len(poses), int),
            bboxes=np.zeros((len(poses), 4), int), instance_ids=np.arange(1, len(poses) + 1)))
        preds = [_prediction(p) for p in poses]
        write_result(results / f"results_test_scene_1_{name}.pkl", ImageResult(
            source="", image_id=index, image_path=f"data/real/test/scene_1/{name}",
            gt_class_ids=class_ids, gt_rts=gt_rts, gt_scales=gt_scales,
            gt_handle_visibility=np.ones(len(poses), int), gt_bboxes=np.zeros((len(poses), 4), int),
            pred_class_ids=class_ids, pred_bboxes=np.tile([0, 0, 10, 10], (len(poses), 1)),
            pred_scores=np.linspace(0.9, 0.5, len(poses)),
            pred_rts=np.stack([p.rt for p in preds]), pred_scales=gt_scales))
    if corrupt_frame is not None:
        name = f"{corrupt_frame:04d}"
        target = root / "color" / f"{name}.png" if layout == "rgbd" else root / f"{name}_color.png"
        target.write_bytes(b"\x89PNG\r\n\x1a\n" + b"not really a png")
    return BoxScene(root, results if layout == "real" else None, gts if layout == "real" else None,
                    all_poses, intrinsics)
