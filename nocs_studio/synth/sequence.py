"""RGB-D sequences of a static tabletop scene filmed by a hand-held camera, in the REAL275 layout.

The realistic test input of the viewer and the annotation workflow: 4-8 category objects (and a
few distractors) rest on the table of a procedural room, and a hand-held camera walks part of
the way around them (``trajectory.orbit_trajectory``). Written like the public real data::

    OUT/real/<split>/scene_<n>/<%04d>_{color,depth,mask,coord}.png, <%04d>_meta.txt
    OUT/real/<split>/scene_<n>/poses.txt             camera-to-world 4x4 per frame (io.camera_poses)
    OUT/gts/real_<split>/results_real_<split>_scene_<n>_<%04d>.pkl
    OUT/obj_models/real_<split>/<name>.obj, <name>.txt

- ``_depth.png`` is the full scene (background and objects) with sensor noise, as REAL275
  stores what its depth camera measured; there is no ``_composed.png``.
- the camera is the REAL275 camera (rescaled with ``scale``); ``poses.txt`` is in the world
  frame of the room: z up, the floor at z = 0, metres, OpenCV camera axes.
- ``_meta.txt`` lists every instance of the scene (``inst_id class_id name``) in every frame,
  with ids fixed over the sequence, as REAL275 does; instances out of view have empty masks.
  The GT pickles list the category objects that show in the frame, with ``gt_instance_ids``.
- the "scans" ``<name>.obj`` are the instances' meshes in metres, centred at their bounding box
  in the canonical (NOCS, y up) orientation, like the public real models; ``<name>.txt`` holds
  the three metric extents. NOCS = vertices / ||extents|| + 0.5.

Every scene is a pure function of (seed, split, scene number, settings), every frame's noise of
(seed, split, scene, frame), so reruns give the same bytes, skip complete frames and rewrite
partial ones.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..categories import MUG, OBJECT_CLASS_IDS
from ..errors import DataError, NocsError
from ..geometry import REAL275_INTRINSICS, Intrinsics, ObjectPose, backproject_image
from ..io.atomic import atomic_write_bytes, deferred_sync
from ..io.camera_poses import POSES_FILE, write_camera_poses
from ..io.dataset import FrameFiles
from ..io.gt_pickles import FrameGroundTruth, gt_pickle_name, write_gt_pickle
from ..io.meta import MetaLine
from ..io.nocs_files import write_color, write_coord, write_depth, write_mask, write_meta
from ..io.obj_models import write_real_extents
from .background import Background
from .generate import GenerateSummary, _check_or_write_settings, check_run_options, run_jobs
from .materials import Material, sample_material
from .photos import photos_digest
from .placement import SupportPlane, detect_support_plane, place_on_plane
from .render import SceneObject, render
from .scenes import TabletopScene, render_boxes, sample_tabletop
from .sensor_noise import CameraNoise, noisy_color, noisy_depth
from .shading import Lighting
from .shapes import SPLITS, ShapeInstance, make_shape, nth_instance_id
from .shapes.catalog import SHAPE_STREAM
from .shapes.distractors import GENERIC_KINDS
from .shapes.importer import load_entry, open_mesh_library
from .trajectory import orbit_trajectory
from .writer import obj_bytes

FRAMES_RANGE = (2, 300)
OBJECTS_RANGE = (1, 8)
POOL_SIZE = 25
"""Instances per class a sequence draws from (the val/test pool size of ``FrameRecipe``)."""
CLUSTER_RADIUS_M = 0.3
"""Objects stand within this distance of the point the camera orbits, so every view sees most."""
REFERENCE_WIDTH = 160
"""Width in pixels of the view the objects are placed in."""
SYNC_BATCH = 10
"""Frames whose data files share one filesystem sync (a kill loses at most this many)."""
_SEQUENCE, _FRAME = 3, 4  # random stream tags (generate.py uses 0-2)


@dataclass(frozen=True)
class SequenceObject:
    """An instance standing still in the room.

    Attributes:
        shape: the model (NOCS - 0.5 units).
        rotation: (3, 3) NOCS frame to world.
        translation: (3,) world position of the NOCS centre (metres).
        material: its look.
        instance_id: its id in every frame's mask and meta file.
    """

    shape: ShapeInstance
    rotation: np.ndarray
    translation: np.ndarray
    material: Material
    instance_id: int

    @property
    def world_rt(self) -> np.ndarray:
        """The 4x4 NOCS-to-world pose [[s R, t], [0, 0, 0, 1]]."""
        rt = np.eye(4)
        rt[:3, :3] = self.shape.scale_m * self.rotation
        rt[:3, 3] = self.translation
        return rt

    def pose_in(self, camera_to_world: np.ndarray) -> ObjectPose:
        """Its pose in the camera frame of a camera at ``camera_to_world``."""
        world_to_camera = np.linalg.inv(camera_to_world)
        r, t = world_to_camera[:3, :3], world_to_camera[:3, 3]
        return ObjectPose(self.shape.class_id, r @ self.rotation, r @ self.translation + t, self.shape.scale_m, self.shape.extents)


@dataclass(frozen=True)
class SequencePlan:
    """Everything that stays fixed over a sequence.

    Attributes:
        scene: the room (its ``background`` is the low-resolution view the objects were placed in).
        camera_to_world: (N, 4, 4) the camera path (world z up, OpenCV camera axes).
        objects: the instances, in instance id order.
        lighting: the lights in the world frame.
        camera_noise: the camera's exposure and gamma (fixed) and blur / noise ranges (per frame).
        intrinsics: the camera of the frames.
    """

    scene: TabletopScene
    camera_to_world: np.ndarray
    objects: tuple[SequenceObject, ...]
    lighting: Lighting
    camera_noise: CameraNoise
    intrinsics: Intrinsics


@dataclass(frozen=True)
class SequenceFrame:
    """One rendered frame of a sequence.

    Attributes:
        rgb: (H, W, 3) uint8 colour.
        depth_m: (H, W) float32 full-scene depth (with sensor noise when asked for).
        instance_ids: (H, W) int32 visible instance per pixel, 0 elsewhere.
        nocs: (H, W, 3) float32 NOCS of the visible objects.
        poses: per scene object (instance id order), its camera-frame pose.
        visible: per scene object, whether any of it shows.
        handle_visible: per scene object, whether a mug's handle shows (True for other classes).
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    instance_ids: np.ndarray
    nocs: np.ndarray
    poses: tuple[ObjectPose, ...]
    visible: tuple[bool, ...]
    handle_visible: tuple[bool, ...]


def _draw_shapes(split: str, rng: np.random.Generator, num_objects: int, distractors: int, meshes: str | None = None) -> list[ShapeInstance]:
    """Distinct instances: every category once before any repeats, then the distractors.

    With ``meshes`` (a mesh folder), the classes it holds are drawn from its meshes.
    """
    classes: list[int] = []
    while len(classes) < num_objects:
        classes.extend(int(c) for c in rng.permutation(OBJECT_CLASS_IDS))
    classes = classes[:num_objects] + [0] * distractors
    library = open_mesh_library(meshes) if meshes else None
    imported = {c: library.of_class(c) for c in set(classes)} if library else {}
    chosen: list[tuple[int, int]] = []
    for c in classes:
        size = len(imported[c]) if imported.get(c) else POOL_SIZE
        n = int(rng.integers(size))
        while (c, n) in chosen and sum(k == c for k, _ in chosen) < size:  # a small library may repeat
            n = int(rng.integers(size))
        chosen.append((c, n))
    # the generic clutter (the annotation accuracy goals are measured with it), not the training
    # data's look-alikes of the categories
    options = {0: {"kinds": GENERIC_KINDS}}
    return [load_entry(imported[c][n]) if imported.get(c) else make_shape(c, nth_instance_id(split, n), **options.get(c, {}))
            for c, n in chosen]


def _inside_a_box(scene: TabletopScene, points: np.ndarray, margin_m: float) -> bool:
    """Whether any point lies within ``margin_m`` of (or inside) one of the scene's boxes."""
    for box in scene.boxes:
        local = (points - box.center) @ box.rotation
        if np.any(np.all(np.abs(local) < box.extents / 2.0 + margin_m, axis=1)):
            return True
    return False


def _near_orbit_centre(scene: TabletopScene) -> np.ndarray:
    """(H, W) bool: reference-view pixels within ``CLUSTER_RADIUS_M`` (horizontally) of the orbit centre."""
    background = scene.background
    world = backproject_image(background.depth_m, background.intrinsics) @ background.camera_to_world[:3, :3].T
    world += background.camera_to_world[:3, 3]
    return np.linalg.norm(world[..., :2] - scene.look_at[:2], axis=-1) < CLUSTER_RADIUS_M


def plan_sequence(
    rng: np.random.Generator,
    *,
    split: str,
    frames: int,
    num_objects: int,
    distractors: int,
    intrinsics: Intrinsics = REAL275_INTRINSICS,
    meshes: str | None = None,
    attempts: int = 30,
) -> SequencePlan:
    """Draw a room, a camera path and ``num_objects`` + ``distractors`` instances resting on its table.

    Objects are placed context-aware in the room's reference view (``placement.place_on_plane``
    on the support plane detected in its depth, limited to the middle of the table), then fixed
    in the world; the path never passes through the furniture. The reference view is rendered
    at ``REFERENCE_WIDTH`` pixels whatever the frames' size: placement needs no more, and the
    scene then does not depend on the output resolution.

    Raises:
        NocsError: no room fitted the objects in ``attempts`` tries (too many objects).
    """
    reference = intrinsics.scaled(REFERENCE_WIDTH / intrinsics.width)
    for _ in range(attempts):
        scene = sample_tabletop(rng, intrinsics=reference)
        support = detect_support_plane(scene.background, seed=0)
        if support is None:
            continue
        # the detected free table, on the exact table plane (the scene knows it)
        table = SupportPlane(scene.table_plane, support.mask)
        near = _near_orbit_centre(scene)
        path = None
        for _ in range(10):
            candidate = orbit_trajectory(rng, scene.look_at, frames=frames)
            if not _inside_a_box(scene, candidate[:, :3, 3], 0.08):
                path = candidate
                break
        if path is None:
            continue
        for _ in range(12):  # placement is cheap next to a new room
            shapes = _draw_shapes(split, rng, num_objects, distractors, meshes)
            shapes.sort(key=lambda s: -s.scale_m)  # the big ones first, while there is room
            poses = place_on_plane(shapes, table, reference, rng, foot_mask=near)
            if all(p is not None for p in poses):
                break
        else:
            continue
        to_world = scene.background.camera_to_world
        objects = tuple(
            SequenceObject(s, to_world[:3, :3] @ p.rotation, to_world[:3, :3] @ p.translation + to_world[:3, 3], sample_material(s, rng), i + 1)
            for i, (s, p) in enumerate(zip(shapes, poses))
        )
        lighting = scene.background.lighting.transformed(to_world[:3, :3], to_world[:3, 3])
        gain, gamma = rng.uniform(0.85, 1.1), rng.uniform(0.85, 1.15)
        noise = CameraNoise(blur_sigma_px=(0.0, 0.7), noise_sigma=(0.003, 0.012), gamma=(gamma, gamma), gain=(gain, gain))
        return SequencePlan(scene, path, objects, lighting, noise, intrinsics)
    raise NocsError(f"could not stand {num_objects + distractors} objects around the middle of a table in "
                    f"{attempts} rooms; ask for fewer (--objects)")


def render_sequence_frame(plan: SequencePlan, index: int, rng: np.random.Generator, *, noise: bool = True) -> SequenceFrame:
    """Render frame ``index`` of a planned sequence (background, objects, shadows, sensor noise)."""
    camera_to_world = plan.camera_to_world[index]
    world_to_camera = np.linalg.inv(camera_to_world)
    r, t = world_to_camera[:3, :3], world_to_camera[:3, 3]
    lighting = plan.lighting.transformed(r, t)
    intrinsics = plan.intrinsics
    rgb, depth, normals = render_boxes(plan.scene.boxes, camera_to_world, intrinsics, lighting)
    background = Background(rgb, depth, intrinsics, lighting, r @ plan.lighting.up, normals=normals, camera_to_world=camera_to_world, name="sequence")
    poses = tuple(obj.pose_in(camera_to_world) for obj in plan.objects)
    scene_objects = [SceneObject(o.shape, p, o.material, o.instance_id) for o, p in zip(plan.objects, poses)]
    rendering = render(scene_objects, intrinsics, background=background)
    visible = tuple(rendering.pixel_counts[o.instance_id] > 0 for o in plan.objects)
    handles = tuple(o.shape.class_id != MUG or rendering.handle_visible(o.instance_id) for o in plan.objects)
    if noise:
        rgb = noisy_color(rendering.rgb, rng, noise=plan.camera_noise)
        # the sensor model the annotation accuracy goals are measured with (``annotate.sequence_eval``):
        # noise, edge and material dropout, without format 5's holes and occlusion bands
        depth = noisy_depth(rendering.depth_m, rng, dropout=rendering.depth_dropout)
    else:
        rgb, depth = rendering.rgb, rendering.depth_m
    return SequenceFrame(rgb, depth, rendering.instance_ids, rendering.nocs, poses, visible, handles)


# ------------------------------------------------------------------------------------------ writing
def scene_folder(out_dir: str | Path, split: str, scene: int) -> Path:
    """``OUT/real/<split>/scene_<n>``."""
    return Path(out_dir) / "real" / split / f"scene_{scene}"


def sequence_gt_path(out_dir: str | Path, split: str, scene: int, index: int) -> Path:
    """The GT pickle of a sequence frame (``gts/real_<split>/results_real_<split>_scene_<n>_<%04d>.pkl``)."""
    return Path(out_dir) / "gts" / f"real_{split}" / gt_pickle_name(f"real_{split}", f"scene_{scene}", f"{index:04d}")


def _frame_complete(out_dir: Path, split: str, scene: int, index: int) -> bool:
    files = FrameFiles(scene_folder(out_dir, split, scene), f"{index:04d}")
    return files.meta.is_file() and sequence_gt_path(out_dir, split, scene, index).is_file()


def write_scan(out_dir: str | Path, split: str, shape: ShapeInstance) -> None:
    """``obj_models/real_<split>/<name>.obj`` (metres, canonical orientation) and ``<name>.txt``."""
    folder = Path(out_dir) / "obj_models" / f"real_{split}"
    if (folder / f"{shape.model_id}.txt").is_file():
        return
    atomic_write_bytes(folder / f"{shape.model_id}.obj", obj_bytes(shape.metric_vertices(), shape.mesh.faces))
    write_real_extents(folder / f"{shape.model_id}.txt", shape.scale_m * np.asarray(shape.extents))


def _bbox(mask: np.ndarray) -> list[int]:
    rows, cols = np.nonzero(mask)
    return [int(rows.min()), int(cols.min()), int(rows.max()) + 1, int(cols.max()) + 1]


def write_sequence_frame(out_dir: str | Path, split: str, scene: int, index: int, plan: SequencePlan, frame: SequenceFrame) -> None:
    """Write one frame's files; its meta file last, so a killed run leaves the frame incomplete."""
    write_sequence_frame_data(out_dir, split, scene, index, plan, frame)
    write_sequence_frame_meta(out_dir, split, scene, index, plan)


def write_sequence_frame_meta(out_dir: str | Path, split: str, scene: int, index: int, plan: SequencePlan) -> None:
    """The meta file (every scene instance, REAL columns); written after the data, it marks the frame complete."""
    files = FrameFiles(scene_folder(out_dir, split, scene), f"{index:04d}")
    write_meta(files.meta, [MetaLine(o.instance_id, o.shape.class_id, model_id=o.shape.model_id) for o in plan.objects])


def write_sequence_frame_data(out_dir: str | Path, split: str, scene: int, index: int, plan: SequencePlan, frame: SequenceFrame) -> None:
    """A frame's images and GT pickle (everything but the meta file)."""
    folder = scene_folder(out_dir, split, scene)
    files = FrameFiles(folder, f"{index:04d}")
    ids = frame.instance_ids
    write_color(files.color, frame.rgb)
    write_depth(files.depth, frame.depth_m)
    write_mask(files.mask, np.where(ids > 0, ids, 255))
    write_coord(files.coord, frame.nocs, ids > 0)
    shown = [k for k, o in enumerate(plan.objects) if frame.visible[k] and o.shape.class_id > 0]
    gt = FrameGroundTruth(
        class_ids=np.array([plan.objects[k].shape.class_id for k in shown], dtype=np.int32),
        rts=np.array([frame.poses[k].rt for k in shown], dtype=np.float64).reshape(-1, 4, 4),
        scales=np.array([frame.poses[k].extents for k in shown], dtype=np.float64).reshape(-1, 3),
        handle_visibility=np.array([int(frame.handle_visible[k]) for k in shown], dtype=np.int32),
        bboxes=np.array([_bbox(ids == plan.objects[k].instance_id) for k in shown], dtype=np.int32).reshape(-1, 4),
        image_path=f"real/{split}/scene_{scene}/{index:04d}",
        instance_ids=np.array([plan.objects[k].instance_id for k in shown], dtype=np.int32),
    )
    write_gt_pickle(sequence_gt_path(out_dir, split, scene, index), gt)


# ------------------------------------------------------------------------------------------ driving
@dataclass(frozen=True)
class SequenceSettings:
    """What decides a sequence's files apart from the seed, split and scene number.

    Attributes:
        frames: frames per sequence.
        num_objects: category objects per scene (None: 4-8, drawn per scene).
        distractors: distractors per scene (None: 0-2, drawn per scene).
        noise: depth sensor and camera noise.
        scale: image size relative to 640x480.
        meshes: a mesh folder (``shapes.importer``) whose classes are drawn from its meshes.
    """

    frames: int = 60
    num_objects: int | None = None
    distractors: int | None = None
    noise: bool = True
    scale: float = 1.0
    meshes: str | None = None

    def check(self) -> None:
        """Raise ``NocsError`` (one line) for settings out of range."""
        if not FRAMES_RANGE[0] <= self.frames <= FRAMES_RANGE[1]:
            raise NocsError(f"--frames must be in {FRAMES_RANGE[0]}..{FRAMES_RANGE[1]}, got {self.frames}")
        if self.num_objects is not None and not OBJECTS_RANGE[0] <= self.num_objects <= OBJECTS_RANGE[1]:
            raise NocsError(f"--objects must be in {OBJECTS_RANGE[0]}..{OBJECTS_RANGE[1]}, got {self.num_objects}")
        if self.distractors is not None and not 0 <= self.distractors <= 4:
            raise NocsError(f"distractors must be in 0..4, got {self.distractors}")
        if not 0 < self.scale <= 1.0 or round(640 * self.scale) < 32:
            raise NocsError(f"--scale must be in (0.05, 1], got {self.scale}")

    @property
    def intrinsics(self) -> Intrinsics:
        return REAL275_INTRINSICS if self.scale == 1.0 else REAL275_INTRINSICS.scaled(self.scale)


SEQUENCE_FORMAT_VERSION = 3
"""Bumped whenever the same seed and settings give other sequences (2: the renderer's and the
sensor noise's format-4 changes, ``generate.FORMAT_VERSION``; 3: format 5's distractors,
photographs and posters; the clutter and the depth keep format 4's generic distractors and
sensor model)."""


def _settings_record(seed: int, settings: SequenceSettings) -> dict:
    k = settings.intrinsics
    return {
        "format": "nocs-studio sequence",
        "version": SEQUENCE_FORMAT_VERSION,
        "shape_stream": SHAPE_STREAM,
        "seed": int(seed),
        "frames": settings.frames,
        "num_objects": settings.num_objects,
        "distractors": settings.distractors,
        "noise": settings.noise,
        "width": k.width,
        "height": k.height,
        "meshes": {"folder": settings.meshes, "digest": open_mesh_library(settings.meshes).digest()} if settings.meshes else None,
        "photos": photos_digest(),
    }


@lru_cache(maxsize=2)
def _plan(split: str, seed: int, scene: int, settings: SequenceSettings) -> SequencePlan:
    """The plan of scene ``scene`` (cached: a worker renders several chunks of one scene)."""
    rng = np.random.default_rng([seed, SPLITS.index(split), _SEQUENCE, scene])
    num_objects = settings.num_objects if settings.num_objects is not None else int(rng.integers(4, 9))
    distractors = settings.distractors if settings.distractors is not None else int(rng.integers(0, 3))
    return plan_sequence(rng, split=split, frames=settings.frames, num_objects=num_objects, distractors=distractors,
                         intrinsics=settings.intrinsics, meshes=settings.meshes)


def _write_scene_files(out_dir: str, split: str, seed: int, scene: int, settings: SequenceSettings) -> None:
    """The scene's scans and camera poses (before its frames, so a complete frame always has them)."""
    plan = _plan(split, seed, scene, settings)
    for obj in plan.objects:
        write_scan(out_dir, split, obj.shape)
    write_camera_poses(scene_folder(out_dir, split, scene) / POSES_FILE, plan.camera_to_world)


def _render_frames(out_dir: str, split: str, seed: int, scene: int, settings: SequenceSettings, indices: tuple[int, ...]) -> tuple[int, int]:
    """Render and write the missing frames among ``indices``; returns (written, skipped)."""
    out = Path(out_dir)
    todo = [i for i in indices if not _frame_complete(out, split, scene, i)]
    plan = _plan(split, seed, scene, settings) if todo else None
    for start in range(0, len(todo), SYNC_BATCH):
        batch = todo[start : start + SYNC_BATCH]
        with deferred_sync():  # one sync for a batch's data files, then the meta files mark them complete
            for index in batch:
                rng = np.random.default_rng([seed, SPLITS.index(split), _FRAME, scene, index])
                write_sequence_frame_data(out, split, scene, index, plan, render_sequence_frame(plan, index, rng, noise=settings.noise))
        with deferred_sync():
            for index in batch:
                write_sequence_frame_meta(out, split, scene, index, plan)
    return len(todo), len(indices) - len(todo)


def generate_sequences(
    out_dir: str | Path,
    *,
    split: str = "test",
    count: int = 1,
    seed: int = 0,
    settings: SequenceSettings = SequenceSettings(),
    workers: int = 1,
    shard: tuple[int, int] = (0, 1),
    progress: bool | str = True,
) -> GenerateSummary:
    """Generate (or complete) scenes ``scene_1`` .. ``scene_<count>`` of ``split`` in the REAL275 layout.

    Args:
        out_dir: dataset root (``real/``, ``gts/`` and ``obj_models/`` go below it).
        split: ``train``, ``val`` or ``test`` (which model instances appear; also the folder name).
        count: number of scenes (all shards together).
        seed: decides every scene.
        settings: frames, objects, noise and image size.
        workers: processes (frames of a scene are shared out in chunks).
        shard: (i, n): this run makes the scenes k (1-based) with (k - 1) % n == i.
        progress: show a tqdm progress bar; a string is its label (default: ``generate <split> scenes``).

    Raises:
        NocsError: bad arguments; DataError: the folder holds another dataset.
    """
    check_run_options(split=split, count=count, workers=workers, shard=shard)
    settings.check()
    if settings.meshes:
        settings = replace(settings, meshes=str(Path(settings.meshes).resolve()))
        open_mesh_library(settings.meshes, validate=True)  # a bad mesh stops the run before it writes
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DataError(out, "exists and is not a folder")
    _check_or_write_settings(out / "real" / split, json.loads(json.dumps(_settings_record(seed, settings))))
    scenes = [k for k in range(1, count + 1) if (k - 1) % shard[1] == shard[0]]
    chunk = max(1, -(-settings.frames // max(1, 2 * workers))) if workers > 1 else settings.frames
    tasks = [(str(out), split, seed, k, settings, tuple(range(s, min(s + chunk, settings.frames))))
             for k in scenes for s in range(0, settings.frames, chunk)]
    start = time.perf_counter()
    from tqdm import tqdm

    for k in scenes:
        _write_scene_files(str(out), split, seed, k, settings)
    label = progress if isinstance(progress, str) else f"generate {split} scenes"
    with tqdm(total=len(scenes) * settings.frames, unit="frame", disable=not progress, desc=label) as bar:
        written, skipped = run_jobs(_render_frames, tasks, workers=workers, bar=bar)
    return GenerateSummary(written, skipped, time.perf_counter() - start)


def generate_sequence(
    out_dir: str | Path,
    *,
    split: str = "test",
    seed: int = 0,
    frames: int = 60,
    num_objects: int | None = None,
    noise: bool = True,
    scene: int = 1,
    scale: float = 1.0,
    progress: bool = False,
) -> Path:
    """Generate one sequence ``OUT/real/<split>/scene_<scene>`` and return its folder.

    Open it with ``nocs_studio.io.dataset.open_nocs_sequence(folder, gts_dir=OUT / "gts")``: the
    ``Sequence`` has ``camera_to_world`` from ``poses.txt`` and GT poses per frame.

    Args:
        out_dir: dataset root.
        split: which model instances appear (``train``, ``val``, ``test``).
        seed: decides the scene (with ``split`` and ``scene``).
        frames: frames in the sequence (2..300).
        num_objects: category objects (None: 4-8).
        noise: depth sensor and camera noise.
        scene: the scene number n of ``scene_<n>``.
        scale: image size relative to 640x480.
        progress: show a tqdm progress bar.
    """
    if scene < 1:
        raise NocsError(f"scene numbers start at 1, got {scene}")
    generate_sequences(
        out_dir, split=split, count=scene, seed=seed, shard=(scene - 1, scene), progress=progress,
        settings=SequenceSettings(frames=frames, num_objects=num_objects, noise=noise, scale=scale),
    )
    return scene_folder(out_dir, split, scene)
