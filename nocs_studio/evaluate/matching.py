"""Greedy matching of score-ordered predictions to ground truth, for all thresholds at once.

The greedy order over predictions is inherently sequential, so each function loops over the (few)
predictions of one image and class and vectorises over the whole threshold grid: the "already
matched" state is a boolean array with one row per threshold.
"""

from __future__ import annotations

import numpy as np


def _first_true(events: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the first True along the last axis, and whether there is one."""
    first = np.argmax(events, axis=-1)
    return first, np.take_along_axis(events, first[..., None], axis=-1)[..., 0]


def match_by_iou(iou: np.ndarray, thresholds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Match predictions (rows, in descending score order) to ground truth by 3D IoU.

    For each threshold and each prediction in row order, the ground truths are visited by
    descending IoU (``np.argsort(row)[::-1]``, so ties order as in the public code); matched ones
    are skipped, the walk stops at the first IoU below the threshold and matches at the first IoU
    strictly above it. An IoU equal to the threshold neither matches nor stops the walk.

    Args:
        iou: (P, G) IoU of each prediction with each ground truth.
        thresholds: (T,) IoU thresholds.

    Returns:
        ``(pred_match, gt_match)``: (T, P) and (T, G) int arrays holding the matched index on the
        other side, -1 where unmatched.
    """
    iou = np.asarray(iou)
    thresholds = np.asarray(thresholds, dtype=np.float64)
    num_pred, num_gt = iou.shape
    pred_match = np.full((len(thresholds), num_pred), -1, dtype=np.int64)
    gt_match = np.full((len(thresholds), num_gt), -1, dtype=np.int64)
    if num_pred == 0 or num_gt == 0:
        return pred_match, gt_match
    # Compare in float64, as the public code compares its float32 IoU with float64 thresholds.
    for i in range(num_pred):
        order = np.argsort(iou[i])[::-1]
        values = iou[i, order].astype(np.float64)
        free = gt_match[:, order] < 0
        above = values > thresholds[:, None]
        below = values < thresholds[:, None]
        first, found = _first_true(free & (above | below))
        rows = np.flatnonzero(found & np.take_along_axis(above, first[:, None], axis=1)[:, 0])
        matched_gt = order[first[rows]]
        gt_match[rows, matched_gt] = i
        pred_match[rows, i] = matched_gt
    return pred_match, gt_match


def match_by_pose(
    degrees: np.ndarray,
    shifts_cm: np.ndarray,
    degree_thresholds: np.ndarray,
    shift_thresholds_cm: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Match predictions (rows, in descending score order) to ground truth by pose error.

    For each (degree, shift) threshold pair and each prediction in row order, the ground truths are
    visited by ascending degrees + cm (``np.argsort``); matched ones are skipped and the first with
    ``degree <= d`` and ``cm <= c`` matches (a failing candidate does not stop the walk).

    Args:
        degrees: (P, G) rotation errors.
        shifts_cm: (P, G) translation errors.
        degree_thresholds: (D,) thresholds in degrees.
        shift_thresholds_cm: (S,) thresholds in cm.

    Returns:
        ``(pred_match, gt_match)``: (D, S, P) and (D, S, G) int arrays of matched indices, -1 where
        unmatched.
    """
    degrees = np.asarray(degrees, dtype=np.float64)
    shifts_cm = np.asarray(shifts_cm, dtype=np.float64)
    d_thr = np.asarray(degree_thresholds, dtype=np.float64)
    s_thr = np.asarray(shift_thresholds_cm, dtype=np.float64)
    num_pred, num_gt = degrees.shape
    pred_match = np.full((len(d_thr), len(s_thr), num_pred), -1, dtype=np.int64)
    gt_match = np.full((len(d_thr), len(s_thr), num_gt), -1, dtype=np.int64)
    if num_pred == 0 or num_gt == 0:
        return pred_match, gt_match
    for i in range(num_pred):
        order = np.argsort(degrees[i] + shifts_cm[i])
        within = (degrees[i, order] <= d_thr[:, None])[:, None, :] & (shifts_cm[i, order] <= s_thr[:, None])[None]
        first, found = _first_true(within & (gt_match[:, :, order] < 0))
        d_idx, s_idx = np.nonzero(found)
        matched_gt = order[first[d_idx, s_idx]]
        gt_match[d_idx, s_idx, matched_gt] = i
        pred_match[d_idx, s_idx, i] = matched_gt
    return pred_match, gt_match
