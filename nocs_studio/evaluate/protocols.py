"""``evaluate``: AP of 3D detection and 6D pose over the full threshold grids, per class and mean.

The procedure is the 2019 NOCS evaluation (see ``../shared/NOCS_FORMAT.md``), vectorised over the
threshold grids. The three protocols differ only in the 3D IoU (see ``iou``); ``nocs2019`` also
stores IoUs in float32 as the public code does (it fills a float32 matrix), which decides the
comparisons of IoUs that are equal to a threshold in float32. In every protocol:

- images are taken in the given order (the loader sorts them by file name) and one with neither
  ground truth nor predictions is skipped, as is one whose ground truth has objects labelled with
  a 2D box only (``ImageResult.gt_pose_known``: scored by ``detection_2d`` alone);
- per image and class, predictions are ranked by ``np.argsort(scores)[::-1]``;
- pose AP uses only the predictions and ground truths matched at IoU 0.1 (``use_matches_for_pose``),
  so its ground-truth count is the number of ground truths matched there, not all of them: this is
  part of the published numbers;
- rotation errors clip the arccos argument (the public code gives NaN there, which passes every
  threshold);
- a class without ground truth is absent (NaN in the curves, ``None`` in ``to_dict``) and the mean
  is over the classes present. The 2019 code averages all six: it scores a class with neither
  ground truth nor predictions 0 and one with only false positives NaN.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ..categories import OBJECT_CLASS_IDS
from ..io.results import ImageResult
from .ap import average_precision
from .grids import DEGREE_THRESHOLDS, IOU_THRESHOLDS, POSE_IOU_INDEX, SHIFT_THRESHOLDS_CM
from .iou import symmetric_max_iou, symmetric_pair
from .matching import match_by_iou, match_by_pose
from .pose_errors import rotation_error_deg, translation_error_cm
from .report import EvalReport

PROTOCOLS: tuple[str, ...] = ("exact", "fixed", "nocs2019")
"""exact: oriented-box IoU; fixed: axis-aligned IoU over the corners; nocs2019: the public code."""


@dataclass(frozen=True)
class _ClassGroup:
    """The objects of one class in one image; predictions in descending score order."""

    class_index: int
    pred_rts: np.ndarray
    pred_scales: np.ndarray
    pred_scores: np.ndarray
    gt_rts: np.ndarray
    gt_scales: np.ndarray
    gt_symmetric: np.ndarray


def _class_groups(results: Sequence[ImageResult]) -> Iterator[_ClassGroup]:
    """Per image (in order, empty ones skipped) and class, the class' GT and ranked predictions."""
    for result in results:
        gt_ids = np.asarray(result.gt_class_ids).astype(np.int64)
        pred_ids = np.asarray(result.pred_class_ids).astype(np.int64)
        if len(gt_ids) == 0 and len(pred_ids) == 0:
            continue
        gt_symmetric = symmetric_pair(gt_ids, result.gt_handle_visibility)
        for class_index, class_id in enumerate(OBJECT_CLASS_IDS):
            gt = gt_ids == class_id
            pred = np.flatnonzero(pred_ids == class_id)
            if not gt.any() and len(pred) == 0:
                continue
            scores = np.asarray(result.pred_scores)[pred]
            ranked = pred[np.argsort(scores)[::-1]]
            yield _ClassGroup(
                class_index,
                np.asarray(result.pred_rts, dtype=np.float64)[ranked],
                np.asarray(result.pred_scales, dtype=np.float64)[ranked],
                np.asarray(result.pred_scores)[ranked],
                np.asarray(result.gt_rts, dtype=np.float64)[gt],
                np.asarray(result.gt_scales, dtype=np.float64)[gt],
                gt_symmetric[gt],
            )


def _all_pairs(groups: list[_ClassGroup], protocol: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IoU, rotation and translation error of every (prediction, GT) pair of every group, flat.

    Group g's P x G matrix is a row-major block of the flat arrays, in group order; one batched
    IoU call covers the whole evaluation.
    """
    pred_index = [np.repeat(np.arange(len(g.pred_rts)), len(g.gt_rts)) for g in groups]
    gt_index = [np.tile(np.arange(len(g.gt_rts)), len(g.pred_rts)) for g in groups]
    if not groups or sum(len(i) for i in pred_index) == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    pred_rts = np.concatenate([g.pred_rts[i] for g, i in zip(groups, pred_index)])
    pred_scales = np.concatenate([g.pred_scales[i] for g, i in zip(groups, pred_index)])
    gt_rts = np.concatenate([g.gt_rts[j] for g, j in zip(groups, gt_index)])
    gt_scales = np.concatenate([g.gt_scales[j] for g, j in zip(groups, gt_index)])
    symmetric = np.concatenate([g.gt_symmetric[j] for g, j in zip(groups, gt_index)])
    iou = symmetric_max_iou(pred_rts, pred_scales, gt_rts, gt_scales, symmetric, method=protocol)
    if protocol == "nocs2019":
        iou = iou.astype(np.float32)
    degrees = rotation_error_deg(pred_rts, gt_rts, symmetric)
    shifts_cm = translation_error_cm(pred_rts, gt_rts)
    return iou, degrees, shifts_cm


def evaluate(results: Sequence[ImageResult], *, protocol: str = "exact") -> EvalReport:
    """Evaluate per-image results: 3D IoU AP and pose AP per class over the full grids.

    Args:
        results: one ``ImageResult`` per image, in the order the images are to be processed (the
            order decides how tied scores rank).
        protocol: one of ``PROTOCOLS``.

    Returns:
        The report: curves (``iou_ap`` classes x 101, ``pose_ap`` classes x 62 x 32, percent),
        counts, the reported metrics, table, JSON dict and plots.
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown evaluation protocol {protocol!r} (choose from {', '.join(PROTOCOLS)})")
    num_classes = len(OBJECT_CLASS_IDS)
    boxes_only = sum(1 for r in results if not r.gt_poses_complete)
    results = [r for r in results if r.gt_poses_complete]
    groups = list(_class_groups(results))
    num_images = sum(1 for r in results if len(r.gt_class_ids) or len(r.pred_class_ids))
    iou_flat, degrees_flat, shifts_flat = _all_pairs(groups, protocol)

    iou_hits: list[list[np.ndarray]] = [[] for _ in range(num_classes)]
    pose_hits: list[list[np.ndarray]] = [[] for _ in range(num_classes)]
    iou_scores: list[list[np.ndarray]] = [[] for _ in range(num_classes)]
    pose_scores: list[list[np.ndarray]] = [[] for _ in range(num_classes)]
    num_gt = np.zeros(num_classes, dtype=np.int64)
    num_pred = np.zeros(num_classes, dtype=np.int64)
    num_gt_pose = np.zeros(num_classes, dtype=np.int64)

    offset = 0
    for group in groups:
        c = group.class_index
        p, g = len(group.pred_rts), len(group.gt_rts)
        num_gt[c] += g
        num_pred[c] += p
        if p == 0:
            continue
        block = slice(offset, offset + p * g)
        offset += p * g
        iou = iou_flat[block].reshape(p, g)
        pred_match, gt_match = match_by_iou(iou, IOU_THRESHOLDS)
        iou_hits[c].append(pred_match >= 0)
        iou_scores[c].append(group.pred_scores)
        kept_pred = pred_match[POSE_IOU_INDEX] >= 0
        kept_gt = gt_match[POSE_IOU_INDEX] >= 0
        if not kept_pred.any():
            continue
        degrees = degrees_flat[block].reshape(p, g)[np.ix_(kept_pred, kept_gt)]
        shifts = shifts_flat[block].reshape(p, g)[np.ix_(kept_pred, kept_gt)]
        pose_match, _ = match_by_pose(degrees, shifts, DEGREE_THRESHOLDS, SHIFT_THRESHOLDS_CM)
        pose_hits[c].append(pose_match >= 0)
        pose_scores[c].append(group.pred_scores[kept_pred])
        num_gt_pose[c] += int(kept_gt.sum())

    iou_ap = np.full((num_classes, len(IOU_THRESHOLDS)), np.nan)
    pose_ap = np.full((num_classes, len(DEGREE_THRESHOLDS), len(SHIFT_THRESHOLDS_CM)), np.nan)
    for c in range(num_classes):
        if num_gt[c] == 0:
            continue
        iou_ap[c] = 100.0 * _class_ap(iou_hits[c], iou_scores[c], int(num_gt[c]), iou_ap.shape[1:])
        pose_ap[c] = 100.0 * _class_ap(pose_hits[c], pose_scores[c], int(num_gt_pose[c]), pose_ap.shape[1:])
    return EvalReport(
        protocol=protocol,
        iou_ap=iou_ap,
        pose_ap=pose_ap,
        num_gt=num_gt,
        num_pred=num_pred,
        num_gt_pose=num_gt_pose,
        num_images=num_images,
        images_without_poses=boxes_only,
    )


def _class_ap(hits: list[np.ndarray], scores: list[np.ndarray], num_gt: int, grid: tuple[int, ...]) -> np.ndarray:
    """AP over a grid from per-image hit arrays (grid..., n_i); 0 where nothing can be matched.

    With no ground truth kept for pose there are no kept predictions either (matching is one to
    one), and the public code's padded recall [0, 1] with precision [0, 0] gives AP 0.
    """
    if num_gt == 0 or not hits:
        return np.zeros(grid)
    return average_precision(np.concatenate(hits, axis=-1), np.concatenate(scores), num_gt)
