"""Ground-truth poses from the labels: fit each instance's NOCS map to its depth, write GT pickles.

The public data derives CAMERA ground truth this way: the NOCS map (``_coord.png``) and the depth of
the same pixels are related by the object's similarity transform, so a robust similarity fit
recovers rotation, translation and scale. CAMERA frames use the object-only ``_depth.png``, the
rendered depth that the NOCS map was rendered with (not the composed depth, whose real
background can have holes and noise). Box extents (``gt_scales``, norm 1 by the GT convention) come from the model's
``obj_models`` file when it can be found, else from the fit (the extents of the visible NOCS
points, which can be smaller than the object's box).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry import ObjectPose, backproject
from .dataset import NocsDataset, open_nocs_dataset
from .gt_pickles import FrameGroundTruth, gt_pickle_name, write_gt_pickle
from .nocs_files import read_coord, read_mask
from .obj_models import find_model_extents


def _print_warning(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


def find_obj_models_dir(data_dir: str | os.PathLike) -> Path | None:
    """The ``obj_models`` folder next to the data: in ``data_dir`` or up to three levels above it."""
    start = Path(data_dir).resolve()
    for folder in [start, *start.parents][:4]:
        if (folder / "obj_models").is_dir():
            return folder / "obj_models"
    return None


def mask_bbox(mask: np.ndarray) -> np.ndarray:
    """(4,) int y1, x1, y2, x2 of a bool mask (end-exclusive, as Mask R-CNN); zeros if empty."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return np.zeros(4, dtype=np.int64)
    return np.array([rows[0], cols[0], rows[-1] + 1, cols[-1] + 1], dtype=np.int64)


def fit_frame_ground_truth(
    dataset: NocsDataset,
    index: int,
    *,
    rng: np.random.Generator,
    obj_models_dir: Path | None = None,
    warn: Callable[[str], None] = _print_warning,
) -> FrameGroundTruth | None:
    """Fit the GT poses of every object instance (class > 0) of frame ``index``.

    Returns:
        The frame's ground truth (instances whose fit fails are warned about and left out), or
        None when the frame has no meta file or no coord map (warned about).

    Raises:
        DataError: a corrupt or mis-sized file of the frame.
    """
    from ..geometry.similarity import FitError, fit_similarity

    record = dataset.records[index]
    files = record.files
    lines = dataset.meta(index)
    if lines is None or not files.coord.is_file():
        missing = files.meta if lines is None else files.coord
        warn(f"{record.frame_id}: skipped, no {missing.name}")
        return None
    ids = read_mask(files.mask)
    nocs_map = read_coord(files.coord)
    depth = dataset.object_depth(index)
    for path, array in ((files.coord, nocs_map), (files.depth, depth)):
        if array.shape[:2] != ids.shape:
            raise DataError(path, f"image is {array.shape[1]}x{array.shape[0]}, but the mask is "
                                  f"{ids.shape[1]}x{ids.shape[0]}")
    intrinsics = dataset.intrinsics_for_image(index, ids.shape[1], ids.shape[0])
    # Stored (0, 0, 0) means "no NOCS value" (it reads as (0, 0, 1)).
    labelled = ~((nocs_map[:, :, 0] == 0) & (nocs_map[:, :, 1] == 0) & (nocs_map[:, :, 2] == 1))

    poses: list[ObjectPose] = []
    bboxes, instance_ids = [], []
    for line in lines:
        if line.class_id == 0:
            continue
        instance = ids == line.instance_id
        points, (rows, cols) = backproject(depth, intrinsics, mask=instance & labelled)
        try:
            fit = fit_similarity(nocs_map[rows, cols], points, rng=rng)
        except FitError as exc:
            warn(f"{record.frame_id}: instance {line.instance_id} ({line.model_key}) skipped: {exc}")
            continue
        extents = None
        if obj_models_dir is not None:
            extents = find_model_extents(obj_models_dir, line, split=record.split)
        if extents is None:
            extents = fit.extents
        poses.append(ObjectPose(line.class_id, fit.rotation, fit.translation, fit.scale, extents))
        bboxes.append(mask_bbox(instance))
        instance_ids.append(line.instance_id)
    return FrameGroundTruth(
        class_ids=np.array([p.class_id for p in poses], dtype=np.int64),
        rts=np.array([p.rt for p in poses]).reshape(-1, 4, 4),
        scales=np.array([p.extents for p in poses]).reshape(-1, 3),
        handle_visibility=np.ones(len(poses), dtype=np.int64),  # unknown from the files: visible
        bboxes=np.array(bboxes, dtype=np.int64).reshape(-1, 4),
        image_path=(files.folder / files.prefix).as_posix(),
        instance_ids=np.array(instance_ids, dtype=np.int64),
    )


def write_gt_poses(
    data_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    seed: int = 0,
    obj_models_dir: str | os.PathLike | None = None,
    warn: Callable[[str], None] = _print_warning,
) -> list[Path]:
    """Fit GT poses for every frame under ``data_dir`` and write one GT pickle per frame.

    Files follow the public layout, ``out_dir/<gt split>/results_<gt split>_<folder>_<frame>.pkl``
    (e.g. ``out/val/results_val_00000_0000.pkl``), each written atomically.

    Args:
        data_dir: a CAMERA or REAL split, frame folder or dataset root (see ``open_nocs_dataset``).
        out_dir: the folder for the GT pickles (``gts`` in the public layout).
        seed: RANSAC seed; the same seed gives the same files.
        obj_models_dir: the ``obj_models`` folder for box extents; default: found next to the data.
        warn: receives one line per skipped frame or instance (default: printed to stderr).

    Returns:
        The paths written, in frame order.

    Raises:
        DataError: the data cannot be opened, or a frame has a corrupt file.
    """
    dataset = open_nocs_dataset(data_dir)
    models = Path(obj_models_dir) if obj_models_dir is not None else find_obj_models_dir(data_dir)
    if obj_models_dir is not None and not models.is_dir():
        raise DataError(models, "obj_models folder not found")
    written = []
    for index, record in enumerate(dataset.records):
        rng = np.random.default_rng([seed & 0xFFFFFFFFFFFFFFFF, index])
        gt = fit_frame_ground_truth(dataset, index, rng=rng, obj_models_dir=models, warn=warn)
        if gt is None:
            continue
        name = gt_pickle_name(record.gt_split, record.folder_name, record.files.prefix)
        path = Path(out_dir) / record.gt_split / name
        write_gt_pickle(path, gt)
        written.append(path)
    return written
