"""Export of the propagated labels in the REAL275 layout (and optionally BOP), all or nothing.

The layout is the public real data's, so ``nocs_studio.io.dataset.open_nocs_dataset`` and training
read it as they read REAL275::

    OUT/real/<split>/scene_<n>/<%04d>_{color,depth,mask,coord}.png, <%04d>_meta.txt, poses.txt,
        intrinsics.json (the frames' camera: the reader uses it instead of REAL275's)
    OUT/gts/real_<split>/results_real_<split>_scene_<n>_<%04d>.pkl
    OUT/obj_models/real_<split>/<name>.obj (metres, canonical), <name>.txt (metric extents)
    OUT/bop/<split>/<%06d scene>/{scene_gt.json, scene_camera.json, mask_visib/<%06d>_<%06d>.png}  (``bop=True``)
    OUT/export.json   what was exported (marks the folder as an export of this tool)

The whole export is written to a temporary sibling folder and renamed into place at the end; a
previous export at ``OUT`` is replaced only then (moved aside, the new one renamed in, the old one
deleted), so a failed or killed export leaves the previous one whole. A folder at ``OUT`` that is
not an export of this tool is never replaced.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nocs_studio.errors import DataError
from nocs_studio.frames import Sequence
from nocs_studio.io.atomic import atomic_write_bytes, atomic_write_text, deferred_sync
from nocs_studio.io.camera_poses import POSES_FILE, write_camera_poses
from nocs_studio.io.dataset import FOLDER_INTRINSICS, FrameFiles
from nocs_studio.io.gt_pickles import FrameGroundTruth, gt_pickle_name, write_gt_pickle
from nocs_studio.io.meta import MetaLine
from nocs_studio.io.nocs_files import write_color, write_coord, write_depth, write_mask, write_meta
from nocs_studio.io.obj_models import write_real_extents

from .labels import Labels
from .propagate import propagate
from .render_labels import LabelObject, RenderedLabels

EXPORT_MARKER = "export.json"
SYNC_BATCH = 20
"""Frames whose files share one filesystem sync."""


@dataclass(frozen=True)
class ExportSummary:
    """What an export wrote.

    Attributes:
        root: the export folder.
        scene_folder: the frames' folder (``real/<split>/scene_<n>``).
        frames: frames written.
        objects: objects labelled.
        visible: per object, the frames it shows in.
    """

    root: Path
    scene_folder: Path
    frames: int
    objects: int
    visible: tuple[int, ...]


def _bbox(mask: np.ndarray) -> list[int]:
    rows, cols = np.nonzero(mask)
    return [int(rows.min()), int(cols.min()), int(rows.max()) + 1, int(cols.max()) + 1]


def _frame_ground_truth(objects: list[LabelObject], rendered: RenderedLabels, image_path: str) -> FrameGroundTruth:
    shown = [i for i, o in enumerate(objects) if rendered.pixel_counts[i] > 0 and o.class_id > 0]
    return FrameGroundTruth(
        class_ids=np.array([objects[i].class_id for i in shown], dtype=np.int32),
        rts=np.array([rendered.poses[i].rt for i in shown], dtype=np.float64).reshape(-1, 4, 4),
        scales=np.array([rendered.poses[i].extents for i in shown], dtype=np.float64).reshape(-1, 3),
        handle_visibility=np.array([int(rendered.poses[i].handle_visible) for i in shown], dtype=np.int32),
        bboxes=np.array([_bbox(rendered.instance_ids == objects[i].instance_id) for i in shown],
                        dtype=np.int32).reshape(-1, 4),
        image_path=image_path,
        instance_ids=np.array([objects[i].instance_id for i in shown], dtype=np.int32),
    )


def _write_models(root: Path, split: str, objects: list[LabelObject]) -> None:
    from nocs_studio.synth.writer import obj_bytes

    folder = root / "obj_models" / f"real_{split}"
    for obj in objects:
        atomic_write_bytes(folder / f"{obj.name}.obj", obj_bytes(obj.model.metric_vertices(), obj.model.faces))
        write_real_extents(folder / f"{obj.name}.txt", obj.model.size_m)


class _BopWriter:
    """BOP's per-scene files: ``scene_gt.json`` (mm), ``scene_camera.json`` and visible masks."""

    def __init__(self, folder: Path, objects: list[LabelObject]):
        self.folder = folder
        self.objects = objects
        self.scene_gt: dict[str, list] = {}
        self.scene_camera: dict[str, dict] = {}

    def add(self, index: int, intrinsics, rendered: RenderedLabels) -> None:
        entries = []
        for i, obj in enumerate(self.objects):
            if rendered.pixel_counts[i] == 0:
                continue
            pose = rendered.poses[i]
            entries.append({"obj_id": obj.instance_id, "cam_R_m2c": pose.rotation.reshape(-1).tolist(),
                            "cam_t_m2c": (1000.0 * pose.translation).tolist()})
            mask = (rendered.instance_ids == obj.instance_id).astype(np.uint8) * 255
            write_mask(self.folder / "mask_visib" / f"{index:06d}_{len(entries) - 1:06d}.png", mask)
        self.scene_gt[str(index)] = entries
        k = intrinsics
        self.scene_camera[str(index)] = {"cam_K": [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0], "depth_scale": 1.0}

    def close(self) -> None:
        atomic_write_text(self.folder / "scene_gt.json", json.dumps(self.scene_gt, indent=1))
        atomic_write_text(self.folder / "scene_camera.json", json.dumps(self.scene_camera, indent=1))


def _replace_folder(temporary: Path, out: Path) -> None:
    """Move the finished export into place, replacing a previous export only now."""
    if not out.exists():
        os.replace(temporary, out)
        return
    aside = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
    os.replace(out, aside / out.name)
    try:
        os.replace(temporary, out)
    except BaseException:
        os.replace(aside / out.name, out)  # put the previous export back
        raise
    shutil.rmtree(aside, ignore_errors=True)


def export_real275(
    out_dir: str | os.PathLike,
    sequence: Sequence,
    camera_to_world: np.ndarray,
    objects: list[LabelObject],
    *,
    split: str = "test",
    scene: int = 1,
    labels: Labels | None = None,
    occlude: bool = True,
    bop: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> ExportSummary:
    """Render the labels into every frame and write them, with the frames, in the REAL275 layout.

    Args:
        out_dir: the export folder (created; a previous export there is replaced whole).
        sequence: the frames (their colour and measured depth are written as they are).
        camera_to_world: (N, 4, 4) the camera poses.
        objects: the labelled objects (``propagate.label_objects``).
        split: the REAL split name (``test``, ``train``): folder and GT names.
        scene: the scene number n of ``scene_<n>``.
        labels: the labels whose per-frame overrides apply.
        occlude: hide surfaces the frames' measured depth shows something in front of.
        bop: also write the BOP files.
        progress: called as ``progress(done, total)`` after each frame.

    Raises:
        DataError: ``out_dir`` exists and is not an export of this tool.
    """
    names = [o.name for o in objects]
    if len(set(names)) != len(names):
        raise ValueError(f"object names must be unique (they name the model files), got {names}")
    out = Path(out_dir)
    if out.exists() and not (out / EXPORT_MARKER).is_file():
        raise DataError(out, f"exists and is not an annotation export (no {EXPORT_MARKER}): choose another folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    temporary = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-"))
    try:
        folder = temporary / "real" / split / f"scene_{scene}"
        folder.mkdir(parents=True)
        _write_models(temporary, split, objects)
        write_camera_poses(folder / POSES_FILE, camera_to_world)
        k = sequence[0].intrinsics
        atomic_write_text(folder / FOLDER_INTRINSICS, json.dumps({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}))
        bop_writer = _BopWriter(temporary / "bop" / split / f"{scene:06d}", objects) if bop else None
        meta = [MetaLine(o.instance_id, o.class_id, model_id=o.name) for o in objects]
        visible = np.zeros(len(objects), dtype=int)
        total = len(sequence)
        frames = propagate(objects, sequence, camera_to_world, labels=labels, occlude=occlude)
        done = 0
        while done < total:
            with deferred_sync():  # one sync per batch instead of two fsyncs per file
                for index, frame, rendered in frames:
                    files = FrameFiles(folder, f"{index:04d}")
                    ids = rendered.instance_ids
                    write_color(files.color, frame.rgb)
                    write_depth(files.depth, frame.depth_m)
                    write_mask(files.mask, np.where(ids > 0, ids, 255))
                    write_coord(files.coord, rendered.nocs, ids > 0)
                    write_meta(files.meta, meta)
                    gt_path = (temporary / "gts" / f"real_{split}"
                               / gt_pickle_name(f"real_{split}", f"scene_{scene}", f"{index:04d}"))
                    write_gt_pickle(gt_path, _frame_ground_truth(objects, rendered, f"real/{split}/scene_{scene}/{index:04d}"))
                    if bop_writer is not None:
                        bop_writer.add(index, frame.intrinsics, rendered)
                    visible += np.asarray(rendered.pixel_counts) > 0
                    done += 1
                    if progress is not None:
                        progress(done, total)
                    if done % SYNC_BATCH == 0:
                        break
        if bop_writer is not None:
            bop_writer.close()
        record = {"format": "nocs-studio annotation export", "version": 1, "split": split, "scene": scene,
                  "frames": total, "frame_ids": list(sequence.frame_ids), "objects": [{"instance_id": o.instance_id, "class_id": o.class_id,
                                                "name": o.name, "model": o.model.source} for o in objects]}
        atomic_write_text(temporary / EXPORT_MARKER, json.dumps(record, indent=1))
        _replace_folder(temporary, out)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    return ExportSummary(out, out / "real" / split / f"scene_{scene}", total, len(objects),
                         tuple(int(v) for v in visible))
