"""Rows of the per-object table: each detection matched to a ground truth, with its errors.

The numbers come from ``nocs_studio.evaluate`` (rotation and translation errors, symmetric 3D
IoU, greedy matching), so the table agrees with ``nocs-studio eval``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nocs_studio.evaluate import (
    match_by_iou,
    rotation_error_deg,
    symmetric_max_iou,
    symmetric_pair,
    translation_error_cm,
)
from nocs_studio.frames import Frame
from nocs_studio.geometry import ObjectPose
from nocs_studio.io.gt_pickles import FrameGroundTruth

from .predictions import FramePredictions, PredictedObject


@dataclass(frozen=True)
class ObjectRow:
    """One detection and its errors against the matched ground truth (NaN where unmatched).

    Attributes:
        index: the detection's index in the frame's predictions.
        class_id: its class.
        score: its score.
        gt_index: the matched ground truth's index, or -1.
        rotation_error_deg: rotation error (symmetry-aware), degrees.
        translation_error_cm: translation error, cm.
        iou_3d: 3D IoU (symmetry-aware) in [0, 1].
        size_error_pct: 100 * ||size_pred - size_gt|| / ||size_gt|| of the metric box sizes.
        inlier_ratio: fraction of the mask's depth points the pose fit kept (NaN: not known).
    """

    index: int
    class_id: int
    score: float
    gt_index: int = -1
    rotation_error_deg: float = math.nan
    translation_error_cm: float = math.nan
    iou_3d: float = math.nan
    size_error_pct: float = math.nan
    inlier_ratio: float = math.nan


def frame_ground_truth(frame: Frame, predictions: FramePredictions | None) -> FrameGroundTruth | None:
    """The GT boxes of a frame: the results pickle's (what eval scores against), else the labels' poses."""
    if predictions is not None and predictions.gt is not None:
        return predictions.gt
    if frame.gt is None:
        return None
    posed = [inst for inst in frame.gt.objects() if inst.pose is not None]
    if not posed:
        return None
    return FrameGroundTruth(
        class_ids=np.array([i.class_id for i in posed]),
        rts=np.stack([i.pose.rt for i in posed]),
        scales=np.stack([i.pose.extents for i in posed]),
        handle_visibility=np.array([int(i.pose.handle_visible) for i in posed]),
        bboxes=np.zeros((len(posed), 4), dtype=int),
        instance_ids=np.array([i.instance_id for i in posed]),
    )


def _metric_size(rt: np.ndarray, extents: np.ndarray) -> np.ndarray:
    try:
        return ObjectPose.from_rt(0, rt, extents).size_m
    except ValueError:  # not a similarity: no size to compare
        return np.full(3, np.nan)


def object_rows(
    objects: tuple[PredictedObject, ...] | list[PredictedObject],
    gt: FrameGroundTruth | None,
    *,
    iou_method: str = "exact",
) -> list[ObjectRow]:
    """Match detections to ground truth per class (score order, highest IoU, IoU > 0) and score them.

    Args:
        objects: the frame's detections.
        gt: its ground truth, or None (then every row is unmatched).
        iou_method: one of ``nocs_studio.evaluate.IOU_METHODS``.
    """
    rows = {i: ObjectRow(i, o.class_id, o.score, inlier_ratio=o.inlier_ratio) for i, o in enumerate(objects)}
    if gt is not None and len(gt) and objects:
        symmetric_gt = symmetric_pair(gt.class_ids, gt.handle_visibility)
        for class_id in sorted({o.class_id for o in objects}):
            preds = sorted((i for i, o in enumerate(objects) if o.class_id == class_id),
                           key=lambda i: -objects[i].score)
            gts = np.flatnonzero(gt.class_ids == class_id)
            if not len(gts):
                continue
            pairs_p = np.repeat(preds, len(gts))
            pairs_g = np.tile(gts, len(preds))
            iou = symmetric_max_iou(
                np.stack([objects[i].rt for i in pairs_p]), np.stack([objects[i].extents for i in pairs_p]),
                gt.rts[pairs_g], gt.scales[pairs_g], symmetric_gt[pairs_g], method=iou_method,
            ).reshape(len(preds), len(gts))
            pred_match, _ = match_by_iou(np.nan_to_num(iou, nan=0.0), np.array([0.0]))
            for row, p in enumerate(preds):
                g_local = int(pred_match[0, row])
                if g_local < 0:
                    continue
                g = int(gts[g_local])
                pred = objects[p]
                size_pred, size_gt = _metric_size(pred.rt, pred.extents), _metric_size(gt.rts[g], gt.scales[g])
                rows[p] = ObjectRow(
                    p, pred.class_id, pred.score, g,
                    rotation_error_deg=float(rotation_error_deg(pred.rt, gt.rts[g], symmetric_gt[g])),
                    translation_error_cm=float(translation_error_cm(pred.rt, gt.rts[g])),
                    iou_3d=float(iou[row, g_local]),
                    size_error_pct=float(100 * np.linalg.norm(size_pred - size_gt) / np.linalg.norm(size_gt)),
                    inlier_ratio=pred.inlier_ratio,
                )
    return [rows[i] for i in range(len(objects))]
