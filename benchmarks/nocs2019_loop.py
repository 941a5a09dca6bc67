"""A deliberately plain, loop-based statement of the 2019 NOCS evaluation: test oracle and baseline.

Written from the protocol's description in words (``shared/NOCS_FORMAT.md`` and the evaluator's
docs), one threshold at a time, one pair at a time, without sharing code with
``nocs_studio.evaluate``. The vectorised evaluator must give the same curves; ``benchmarks/eval.py``
times this as the baseline. The arccos argument is clipped here too (the public code does not).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from nocs_studio.geometry.boxes import box_corners

IOU_THRESHOLDS = list(np.linspace(0, 1, 101))
DEGREE_THRESHOLDS = list(range(0, 61)) + [360]
SHIFT_THRESHOLDS = list(np.linspace(0, 1, 31) * 15) + [100]
POSE_IOU_THRESHOLD = 0.1
SYMMETRIC_NAMES = ("bottle", "bowl", "can")
NAMES = ("BG", "bottle", "bowl", "camera", "can", "laptop", "mug")

PairIou = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], float]


def corner_iou(rt_1, rt_2, scales_1, scales_2, *, axis: int) -> float:
    """IoU of two posed boxes from their 3x8 corner arrays reduced over ``axis`` (0: the quirk)."""
    def corners(rt, scales):
        homogeneous = np.vstack([box_corners(scales).T, np.ones((1, 8))])
        return (rt @ homogeneous)[:3, :]

    c1, c2 = corners(rt_1, scales_1), corners(rt_2, scales_2)
    hi_1, lo_1 = np.amax(c1, axis=axis), np.amin(c1, axis=axis)
    hi_2, lo_2 = np.amax(c2, axis=axis), np.amin(c2, axis=axis)
    overlap = np.minimum(hi_1, hi_2) - np.maximum(lo_1, lo_2)
    intersection = 0.0 if np.amin(overlap) < 0 else np.prod(overlap)
    union = np.prod(hi_1 - lo_1) + np.prod(hi_2 - lo_2) - intersection
    return intersection / union


def quirk_iou(rt_1, rt_2, scales_1, scales_2) -> float:
    """The public code's IoU: max/min over axis 0 of the 3x8 corners (per corner, over x, y, z)."""
    return corner_iou(rt_1, rt_2, scales_1, scales_2, axis=0)


def fixed_iou(rt_1, rt_2, scales_1, scales_2) -> float:
    """Axis-aligned IoU: max/min over the 8 corners."""
    return corner_iou(rt_1, rt_2, scales_1, scales_2, axis=1)


def y_rotation(theta: float) -> np.ndarray:
    return np.array([
        [np.cos(theta), 0, np.sin(theta), 0],
        [0, 1, 0, 0],
        [-np.sin(theta), 0, np.cos(theta), 0],
        [0, 0, 0, 1],
    ])


def pair_iou_with_symmetry(pred_rt, gt_rt, pred_scales, gt_scales, symmetric: bool, iou: PairIou) -> float:
    if not symmetric:
        return iou(pred_rt, gt_rt, pred_scales, gt_scales)
    best = 0
    for i in range(20):
        best = max(best, iou(pred_rt @ y_rotation(2 * math.pi * i / float(20)), gt_rt, pred_scales, gt_scales))
    return best


def pose_error(pred_rt, gt_rt, symmetric: bool) -> tuple[float, float]:
    r1 = pred_rt[:3, :3] / np.cbrt(np.linalg.det(pred_rt[:3, :3]))
    r2 = gt_rt[:3, :3] / np.cbrt(np.linalg.det(gt_rt[:3, :3]))
    if symmetric:
        y = np.array([0, 1, 0])
        y1, y2 = r1 @ y, r2 @ y
        cos = y1.dot(y2) / (np.linalg.norm(y1) * np.linalg.norm(y2))
    else:
        cos = (np.trace(r1 @ r2.T) - 1) / 2
    theta = np.arccos(min(1.0, max(-1.0, cos))) * 180 / np.pi
    shift = np.linalg.norm(pred_rt[:3, 3] - gt_rt[:3, 3]) * 100
    return theta, shift


def iou_matches(overlaps: np.ndarray):
    num_pred, num_gt = overlaps.shape
    pred_matches = -1 * np.ones((len(IOU_THRESHOLDS), num_pred))
    gt_matches = -1 * np.ones((len(IOU_THRESHOLDS), num_gt))
    for s, thres in enumerate(IOU_THRESHOLDS):
        for i in range(num_pred):
            for j in np.argsort(overlaps[i])[::-1]:
                if gt_matches[s, j] > -1:
                    continue
                if overlaps[i, j] < thres:
                    break
                if overlaps[i, j] > thres:
                    gt_matches[s, j] = i
                    pred_matches[s, i] = j
                    break
    return pred_matches, gt_matches


def pose_matches(errors: np.ndarray, num_pred: int, num_gt: int):
    pred_matches = -1 * np.ones((len(DEGREE_THRESHOLDS), len(SHIFT_THRESHOLDS), num_pred))
    gt_matches = -1 * np.ones((len(DEGREE_THRESHOLDS), len(SHIFT_THRESHOLDS), num_gt))
    if num_pred == 0 or num_gt == 0:
        return pred_matches, gt_matches
    for d, degree_thres in enumerate(DEGREE_THRESHOLDS):
        for s, shift_thres in enumerate(SHIFT_THRESHOLDS):
            for i in range(num_pred):
                for j in np.argsort(np.sum(errors[i], axis=-1)):
                    if gt_matches[d, s, j] > -1:
                        continue
                    if errors[i, j, 0] <= degree_thres and errors[i, j, 1] <= shift_thres:
                        gt_matches[d, s, j] = i
                        pred_matches[d, s, i] = j
                        break
    return pred_matches, gt_matches


def voc_ap(pred_match: np.ndarray, scores: np.ndarray, num_gt: int) -> float:
    order = np.argsort(scores)[::-1]
    pred_match = pred_match[order]
    precisions = np.cumsum(pred_match > -1) / (np.arange(len(pred_match)) + 1)
    recalls = np.cumsum(pred_match > -1).astype(np.float32) / num_gt
    precisions = np.concatenate([[0], precisions, [0]])
    recalls = np.concatenate([[0], recalls, [1]])
    for i in range(len(precisions) - 2, -1, -1):
        precisions[i] = max(precisions[i], precisions[i + 1])
    steps = np.where(recalls[:-1] != recalls[1:])[0] + 1
    return float(np.sum((recalls[steps] - recalls[steps - 1]) * precisions[steps]))


def evaluate_loop(results: Sequence, *, protocol: str = "nocs2019", pair_iou: PairIou | None = None) -> dict:
    """The 2019 evaluation, plainly.

    Args:
        results: ``ImageResult`` objects (or anything with the same attributes), in order.
        protocol: "nocs2019" (quirk IoU, stored in float32 as the public code does) or "fixed".
        pair_iou: overrides the pair IoU (e.g. an oriented-box IoU), stored in float64.

    Returns:
        ``{"iou_ap": (6, 101), "pose_ap": (6, 62, 32)`` fractions with NaN rows for classes without
        ground truth, ``"num_gt"``, ``"num_gt_pose"``: (6,) ints``}``.
    """
    iou = pair_iou or (quirk_iou if protocol == "nocs2019" else fixed_iou)
    iou_dtype = np.float32 if protocol == "nocs2019" and pair_iou is None else np.float64
    n_iou, n_deg, n_shift = len(IOU_THRESHOLDS), len(DEGREE_THRESHOLDS), len(SHIFT_THRESHOLDS)
    iou_pred_all = [np.zeros((n_iou, 0)) for _ in range(7)]
    iou_scores_all = [np.zeros((n_iou, 0)) for _ in range(7)]
    num_gt = [0] * 7
    pose_pred_all = [np.zeros((n_deg, n_shift, 0)) for _ in range(7)]
    pose_scores_all = [np.zeros((n_deg, n_shift, 0)) for _ in range(7)]
    num_gt_pose = [0] * 7
    pose_index = IOU_THRESHOLDS.index(POSE_IOU_THRESHOLD)

    for result in results:
        gt_ids = np.asarray(result.gt_class_ids)
        pred_ids = np.asarray(result.pred_class_ids)
        if len(gt_ids) == 0 and len(pred_ids) == 0:
            continue
        for c in range(1, 7):
            gt_rts = np.asarray(result.gt_rts)[gt_ids == c]
            gt_scales = np.asarray(result.gt_scales)[gt_ids == c]
            if NAMES[c] == "mug":
                visibility = np.asarray(result.gt_handle_visibility)[gt_ids == c]
            else:
                visibility = np.ones(len(gt_rts))
            pred_rts = np.asarray(result.pred_rts)[pred_ids == c]
            pred_scales = np.asarray(result.pred_scales)[pred_ids == c]
            pred_scores = np.asarray(result.pred_scores)[pred_ids == c]
            order = np.argsort(pred_scores)[::-1]
            pred_rts, pred_scales, pred_scores = pred_rts[order], pred_scales[order], pred_scores[order]
            symmetric = [NAMES[c] in SYMMETRIC_NAMES or (NAMES[c] == "mug" and v == 0) for v in visibility]

            overlaps = np.zeros((len(pred_rts), len(gt_rts)), dtype=iou_dtype)
            for i in range(len(pred_rts)):
                for j in range(len(gt_rts)):
                    overlaps[i, j] = pair_iou_with_symmetry(
                        pred_rts[i], gt_rts[j], pred_scales[i], gt_scales[j], symmetric[j], iou
                    )
            pred_match, gt_match = iou_matches(overlaps)
            iou_pred_all[c] = np.concatenate([iou_pred_all[c], pred_match], axis=-1)
            iou_scores_all[c] = np.concatenate([iou_scores_all[c], np.tile(pred_scores, (n_iou, 1))], axis=-1)
            num_gt[c] += len(gt_rts)

            keep_pred = pred_match[pose_index] > -1
            keep_gt = gt_match[pose_index] > -1
            kept_pred_rts, kept_scores = pred_rts[keep_pred], pred_scores[keep_pred]
            kept_gt_rts = gt_rts[keep_gt]
            kept_symmetric = [s for s, k in zip(symmetric, keep_gt) if k]
            errors = np.zeros((len(kept_pred_rts), len(kept_gt_rts), 2))
            for i in range(len(kept_pred_rts)):
                for j in range(len(kept_gt_rts)):
                    errors[i, j] = pose_error(kept_pred_rts[i], kept_gt_rts[j], kept_symmetric[j])
            pose_pred, _ = pose_matches(errors, len(kept_pred_rts), len(kept_gt_rts))
            pose_pred_all[c] = np.concatenate([pose_pred_all[c], pose_pred], axis=-1)
            pose_scores_all[c] = np.concatenate(
                [pose_scores_all[c], np.tile(kept_scores, (n_deg, n_shift, 1))], axis=-1
            )
            num_gt_pose[c] += len(kept_gt_rts)

    iou_ap = np.full((6, n_iou), np.nan)
    pose_ap = np.full((6, n_deg, n_shift), np.nan)
    for c in range(1, 7):
        if num_gt[c] == 0:
            continue
        for s in range(n_iou):
            iou_ap[c - 1, s] = voc_ap(iou_pred_all[c][s], iou_scores_all[c][s], num_gt[c])
        for d in range(n_deg):
            for s in range(n_shift):
                # With no kept GT there is no kept prediction either: the padded curve gives AP 0.
                pose_ap[c - 1, d, s] = voc_ap(
                    pose_pred_all[c][d, s], pose_scores_all[c][d, s], num_gt_pose[c]
                )
    return {
        "iou_ap": iou_ap,
        "pose_ap": pose_ap,
        "num_gt": np.array(num_gt[1:]),
        "num_gt_pose": np.array(num_gt_pose[1:]),
    }
