"""Writing generated frames in the public CAMERA layout (``shared/NOCS_FORMAT.md``).

::

    OUT/camera/<split>/<%05d>/<%04d>_{color,depth,composed,mask,coord}.png, <%04d>_meta.txt
    OUT/gts/<split>/results_<split>_<%05d>_<%04d>.pkl
    OUT/obj_models/<split>/<synset>/<model_id>/{model.obj,bbox.txt}

``_depth.png`` holds the objects' clean synthetic depth only, as in the public CAMERA data;
``_composed.png`` holds the full scene (background and objects, with sensor noise), which is what
a real RGB-D camera (and REAL275's ``_depth.png``) gives and what the project's reader uses as the
frame's depth. ``model.obj`` is the canonical mesh in NOCS - 0.5 units (unit bounding-box
diagonal, not z-flipped). The meta file is written last: a frame is complete when it exists.
``generate`` writes a folder's data files in one ``deferred_sync`` batch and its meta files
after it, so a complete frame's data is on disk even after a power cut.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..categories import BOTTLE, BOWL, CAMERA, CAN, LAPTOP, MUG
from ..io.atomic import atomic_write_bytes
from ..io.dataset import FrameFiles
from ..io.gt_pickles import FrameGroundTruth, gt_pickle_name, write_gt_pickle
from ..io.meta import MetaLine
from ..io.nocs_files import write_color, write_composed_depth, write_coord, write_depth, write_mask, write_meta
from ..io.obj_models import write_bbox_extents
from .compose import SyntheticFrame
from .shapes import ShapeInstance

FRAMES_PER_FOLDER = 10

SYNSET_IDS: dict[int, str] = {
    BOTTLE: "02876657",
    BOWL: "02880940",
    CAMERA: "02942699",
    CAN: "02946921",
    LAPTOP: "03642806",
    MUG: "03797390",
    0: "distractor",
}
"""ShapeNet synset ids of the six categories (as in the public meta files); ours for distractors."""


def frame_location(index: int) -> tuple[str, str]:
    """(folder, prefix) of frame ``index``: ``("00012", "0003")`` for frame 123."""
    return f"{index // FRAMES_PER_FOLDER:05d}", f"{index % FRAMES_PER_FOLDER:04d}"


def frame_files(out_dir: str | Path, split: str, index: int) -> FrameFiles:
    """The per-frame files of frame ``index`` of ``split`` under ``out_dir``."""
    folder, prefix = frame_location(index)
    return FrameFiles(Path(out_dir) / "camera" / split / folder, prefix)


def gt_pickle_path(out_dir: str | Path, split: str, index: int) -> Path:
    """The GT pickle of frame ``index`` (``gts/<split>/results_<split>_<folder>_<frame>.pkl``)."""
    folder, prefix = frame_location(index)
    return Path(out_dir) / "gts" / split / gt_pickle_name(split, folder, prefix)


def frame_is_complete(out_dir: str | Path, split: str, index: int) -> bool:
    """Whether frame ``index`` was fully written (its meta file and GT pickle exist)."""
    return frame_files(out_dir, split, index).meta.is_file() and gt_pickle_path(out_dir, split, index).is_file()


def model_folder(out_dir: str | Path, split: str, shape: ShapeInstance) -> Path:
    """``obj_models/<split>/<synset>/<model_id>`` of a shape."""
    return Path(out_dir) / "obj_models" / split / SYNSET_IDS[shape.class_id] / shape.model_id


def obj_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """A Wavefront OBJ of a triangle mesh (``v`` and 1-based ``f`` lines), 9 significant digits.

    One C-level format over all numbers: ~20x faster than trimesh's exporter, which dominated
    writing the models of a frame.
    """
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3) + 1
    text = ("v %.9g %.9g %.9g\n" * len(vertices)) % tuple(vertices.ravel().tolist())
    text += ("f %d %d %d\n" * len(faces)) % tuple(faces.ravel().tolist())
    return text.encode("ascii")


def write_model(out_dir: str | Path, split: str, shape: ShapeInstance) -> None:
    """Write a shape's ``model.obj`` and ``bbox.txt`` unless they are there already."""
    folder = model_folder(out_dir, split, shape)
    if (folder / "bbox.txt").is_file():
        return
    atomic_write_bytes(folder / "model.obj", obj_bytes(shape.mesh.vertices, shape.mesh.faces))
    write_bbox_extents(folder / "bbox.txt", shape.extents)


def _bbox(mask: np.ndarray) -> list[int]:
    """y1, x1, y2, x2 of a mask (exclusive end, as the public code's ``extract_bboxes``)."""
    # the occupied rows and columns: two reductions, ~5x faster than listing every pixel
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return [int(rows[0]), int(cols[0]), int(rows[-1]) + 1, int(cols[-1]) + 1]


def frame_ground_truth(frame: SyntheticFrame, image_path: str) -> FrameGroundTruth:
    """The GT of a frame's category objects (distractors are not ground truth)."""
    ids = frame.rendering.instance_ids
    objects = [(o, h) for o, h in zip(frame.objects, frame.handle_visible) if o.shape.class_id > 0]
    return FrameGroundTruth(
        class_ids=np.array([o.shape.class_id for o, _ in objects], dtype=np.int32),
        rts=np.array([o.pose.rt for o, _ in objects], dtype=np.float64).reshape(-1, 4, 4),
        scales=np.array([o.pose.extents for o, _ in objects], dtype=np.float64).reshape(-1, 3),
        handle_visibility=np.array([int(h) for _, h in objects], dtype=np.int32),
        bboxes=np.array([_bbox(ids == o.instance_id) for o, _ in objects], dtype=np.int32).reshape(-1, 4),
        image_path=image_path,
        instance_ids=np.array([o.instance_id for o, _ in objects], dtype=np.int32),
    )


def write_frame(out_dir: str | Path, split: str, index: int, frame: SyntheticFrame) -> None:
    """Write all files of frame ``index``; the meta file last, so a killed run leaves it incomplete."""
    write_frame_data(out_dir, split, index, frame)
    write_frame_meta(out_dir, split, index, frame)


def write_frame_data(out_dir: str | Path, split: str, index: int, frame: SyntheticFrame) -> None:
    """Everything of frame ``index`` but its meta file (the models, images and GT pickle)."""
    files = frame_files(out_dir, split, index)
    for obj in frame.objects:
        write_model(out_dir, split, obj.shape)
    ids = frame.rendering.instance_ids
    write_color(files.color, frame.rgb)
    write_depth(files.depth, frame.object_depth_m)
    write_composed_depth(files.composed, frame.depth_m)
    write_mask(files.mask, np.where(ids > 0, ids, 255))
    write_coord(files.coord, frame.rendering.nocs, ids > 0)
    folder, prefix = frame_location(index)
    write_gt_pickle(gt_pickle_path(out_dir, split, index), frame_ground_truth(frame, f"camera/{split}/{folder}/{prefix}"))


def frame_meta_lines(frame: SyntheticFrame) -> list[MetaLine]:
    """The meta lines of a frame (``inst_id class_id synset_id model_id``, instance id order)."""
    return [
        MetaLine(o.instance_id, o.shape.class_id, model_id=o.shape.model_id, synset_id=SYNSET_IDS[o.shape.class_id])
        for o in frame.objects
    ]


def write_frame_meta(out_dir: str | Path, split: str, index: int, frame: SyntheticFrame) -> None:
    """The meta file of frame ``index``: written after its data, it marks the frame complete."""
    write_meta(frame_files(out_dir, split, index).meta, frame_meta_lines(frame))
