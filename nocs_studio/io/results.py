"""Per-image results pickles in the public NOCS format (what a detector writes, what eval reads)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError
from .atomic import atomic_write_bytes
from .pickle_fields import PickleFields, exact_last_row, fix_boxes
from .portable_pickle import portable_pickle_bytes
from .safe_pickle import safe_load_pickle


@dataclass(frozen=True)
class ImageResult:
    """One image's ground truth and predictions, as in a public ``results_*.pkl``.

    Arrays are validated on load: G ground-truth and P predicted objects.

    Attributes:
        source: the file this came from (for error messages); "" if built in memory.
        image_id: the image's id (any int or str the writer used).
        image_path: the image's path prefix as written by the detector.
        gt_class_ids: (G,) int.
        gt_rts: (G, 4, 4) float, last row [0, 0, 0, 1].
        gt_scales: (G, 3) float NOCS extents.
        gt_handle_visibility: (G,) int (1 where the file has none).
        gt_bboxes: (G, 4) int y1, x1, y2, x2 (zeros where the file has none).
        pred_class_ids: (P,) int.
        pred_bboxes: (P, 4) int y1, x1, y2, x2.
        pred_scores: (P,) float.
        pred_rts: (P, 4, 4) float, last row [0, 0, 0, 1].
        pred_scales: (P, 3) float NOCS extents.
        gt_pose_known: (G,) int, 0 for a GT object labelled with a 2D box only (its ``gt_RTs`` /
            ``gt_scales`` rows are placeholders); None: every pose known. Our extension (field
            ``gt_pose_known``, written only when some pose is unknown): the 3D evaluation leaves
            such images out, the 2D one scores them.
    """

    source: str
    image_id: int | str
    image_path: str
    gt_class_ids: np.ndarray
    gt_rts: np.ndarray
    gt_scales: np.ndarray
    gt_handle_visibility: np.ndarray
    gt_bboxes: np.ndarray
    pred_class_ids: np.ndarray
    pred_bboxes: np.ndarray
    pred_scores: np.ndarray
    pred_rts: np.ndarray
    pred_scales: np.ndarray
    gt_pose_known: np.ndarray | None = None

    @property
    def gt_poses_complete(self) -> bool:
        """Whether every GT object has a pose (so the image can be scored in 3D)."""
        return self.gt_pose_known is None or bool(np.all(np.asarray(self.gt_pose_known) != 0))


_REQUIRED_FIELDS = ("gt_class_ids", "gt_RTs", "gt_scales", "pred_class_ids", "pred_bboxes",
                    "pred_scores", "pred_RTs", "pred_scales")
"""Fields a results pickle must have (``gt_handle_visibility`` and ``gt_bboxes`` have defaults)."""


def result_from_dict(data: object, *, source: str | os.PathLike = "") -> ImageResult:
    """Validate an unpickled results dict and build an ``ImageResult``.

    Counts: G = len(gt_class_ids), P = len(pred_class_ids); every other gt_/pred_ field must agree.
    A missing ``gt_handle_visibility`` means all 1, a missing ``gt_bboxes`` zeros, a missing
    ``image_id`` the file name without ``results_``, a missing ``image_path`` "".

    Raises:
        DataError: naming ``source`` and the field, for a missing field, a wrong shape or count,
            a non-finite value, a class id outside 0..6 or a pose whose last row is not exactly
            [0, 0, 0, 1].
    """
    fields = PickleFields(source, data)
    for name in _REQUIRED_FIELDS:
        if not fields.has(name):
            raise fields.error(name, "missing field")
    gt_class_ids = fields.class_ids("gt_class_ids")
    pred_class_ids = fields.class_ids("pred_class_ids")
    n_gt, n_pred = len(gt_class_ids), len(pred_class_ids)
    stem = Path(os.fspath(source)).stem
    return ImageResult(
        source=os.fspath(source),
        image_id=fields.image_id("image_id", stem.removeprefix("results_")),
        image_path=fields.text("image_path", ""),
        gt_class_ids=gt_class_ids,
        gt_rts=fields.poses("gt_RTs", n_gt),
        gt_scales=fields.scales("gt_scales", n_gt),
        gt_handle_visibility=fields.int_vector("gt_handle_visibility", n_gt, default=1),
        gt_bboxes=fields.boxes("gt_bboxes", n_gt, required=False),
        pred_class_ids=pred_class_ids,
        pred_bboxes=fields.boxes("pred_bboxes", n_pred),
        pred_scores=fields.float_vector("pred_scores", n_pred),
        pred_rts=fields.poses("pred_RTs", n_pred),
        pred_scales=fields.scales("pred_scales", n_pred),
        gt_pose_known=fields.int_vector("gt_pose_known", n_gt) if fields.has("gt_pose_known") else None,
    )


def load_result(path: str | os.PathLike) -> ImageResult:
    """Load and validate one ``results_*.pkl`` (restricted unpickler; see ``result_from_dict``).

    Raises:
        DataError: unreadable or unsafe pickle, or any invalid field (named in the message).
    """
    return result_from_dict(safe_load_pickle(path), source=path)


def load_results_dir(path: str | os.PathLike) -> list[ImageResult]:
    """Load every ``results_*.pkl`` directly in the folder ``path``, sorted by file name.

    Raises:
        DataError: the folder is missing, is not a folder, holds no ``results_*.pkl``, or one of
            the files is invalid (the first one found, by name).
    """
    folder = Path(path)
    if not folder.exists():
        raise DataError(folder, "results folder not found")
    if not folder.is_dir():
        raise DataError(folder, "is not a folder (expected a folder of results_*.pkl files)")
    files = sorted(p for p in folder.glob("results_*.pkl") if p.is_file())
    if not files:
        raise DataError(folder, "no results_*.pkl files in this folder")
    return [load_result(p) for p in files]


def result_to_dict(result: ImageResult) -> dict:
    """The plain dict of a results pickle, as the public evaluation reads it.

    Arrays: class ids and handle visibility int32; boxes int32 y1, x1, y2, x2, the predicted ones
    made at least 1 px (the public code drops all-zero ``pred_bboxes`` rows, which would shift
    every later prediction against its score and pose); poses float64 with the last row
    exactly [0, 0, 0, 1]; scales and scores float64.

    Raises:
        ValueError: inconsistent counts, non-finite values or a pose that is not a pose.
    """
    data = {
        "image_id": result.image_id.item() if isinstance(result.image_id, np.generic) else result.image_id,
        "image_path": str(result.image_path),
        "gt_class_ids": np.asarray(result.gt_class_ids).reshape(-1).astype(np.int32),
        "gt_bboxes": np.asarray(result.gt_bboxes).reshape(-1, 4).astype(np.int32),
        "gt_RTs": exact_last_row(result.gt_rts, name="gt_RTs"),
        "gt_scales": np.asarray(result.gt_scales, dtype=np.float64).reshape(-1, 3),
        "gt_handle_visibility": np.asarray(result.gt_handle_visibility).reshape(-1).astype(np.int32),
        "pred_class_ids": np.asarray(result.pred_class_ids).reshape(-1).astype(np.int32),
        "pred_bboxes": fix_boxes(result.pred_bboxes),
        "pred_scores": np.asarray(result.pred_scores, dtype=np.float64).reshape(-1),
        "pred_RTs": exact_last_row(result.pred_rts, name="pred_RTs"),
        "pred_scales": np.asarray(result.pred_scales, dtype=np.float64).reshape(-1, 3),
    }
    if not result.gt_poses_complete:
        data["gt_pose_known"] = np.asarray(result.gt_pose_known).reshape(-1).astype(np.int32)
    try:  # the reader's checks, so that we never write a file we would refuse to read
        result_from_dict(data, source=result.source or "<result>")
    except DataError as exc:
        raise ValueError(f"invalid result: {exc}") from None
    return data


def write_result(path: str | os.PathLike, result: ImageResult) -> None:
    """Write ``result`` as a results pickle atomically, loadable under numpy 1.x and 2.x."""
    atomic_write_bytes(path, portable_pickle_bytes(result_to_dict(result)))
