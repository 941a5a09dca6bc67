"""3D IoU of predicted and ground-truth boxes under the three protocols, symmetry included.

- ``nocs2019``: the public 2019 code's box IoU. It arranges the 8 posed corners as a 3x8 array and
  takes max/min over axis 0, i.e. over the x, y, z of each corner instead of over the corners: each
  corner k becomes an "interval" [min(x_k, y_k, z_k), max(x_k, y_k, z_k)], the volume is the
  product of the 8 interval lengths and the intersection the product of the 8 overlaps (0 if any
  is negative). The number depends on the corner order and on where the camera is.
- ``fixed``: the same code reducing over the 8 corners, i.e. the IoU of the axis-aligned boxes (in
  the camera frame) around the two posed boxes.
- ``exact``: the IoU of the oriented boxes (``nocs_studio.geometry.box_iou.oriented_box_iou``).

For a symmetric pair (see ``symmetric_pair``) every protocol takes the maximum over the
prediction's pose right-multiplied by ``SYMMETRY_STEPS`` rotations about y (2 pi i / 20).
"""

from __future__ import annotations

import numpy as np

from ..categories import MUG, SYMMETRIC_CLASS_IDS
from ..geometry.boxes import posed_box_corners
from ..geometry.transforms import rotation_about_y
from .grids import SYMMETRY_STEPS

IOU_METHODS = ("exact", "fixed", "nocs2019")


def symmetry_rotations(steps: int = SYMMETRY_STEPS) -> np.ndarray:
    """(steps, 4, 4) rotations about y by 2 pi i / steps, i = 0..steps-1 (the first is exact I)."""
    angles = 2 * np.pi * np.arange(steps) / float(steps)
    rotations = np.zeros((steps, 4, 4))
    rotations[:, :3, :3] = rotation_about_y(angles)
    rotations[:, 3, 3] = 1.0
    return rotations


def interval_box_iou(lo_a: np.ndarray, hi_a: np.ndarray, lo_b: np.ndarray, hi_b: np.ndarray) -> np.ndarray:
    """IoU of boxes given as per-axis intervals [lo, hi] along the last axis (any number of axes).

    The intersection is 0 as soon as one axis' overlap is negative, as in the public code.
    """
    overlap = np.minimum(hi_a, hi_b) - np.maximum(lo_a, lo_b)
    intersection = np.where(np.any(overlap < 0, axis=-1), 0.0, np.prod(overlap, axis=-1))
    union = np.prod(hi_a - lo_a, axis=-1) + np.prod(hi_b - lo_b, axis=-1) - intersection
    with np.errstate(divide="ignore", invalid="ignore"):
        return intersection / union


def corner_box_iou(
    rt_a: np.ndarray, scales_a: np.ndarray, rt_b: np.ndarray, scales_b: np.ndarray, *, method: str
) -> np.ndarray:
    """Axis-aligned IoU of posed NOCS boxes: ``method`` "fixed" (over corners) or "nocs2019" (quirk).

    Args:
        rt_a, rt_b: (..., 4, 4) poses (broadcast together).
        scales_a, scales_b: (..., 3) NOCS box extents.
        method: "fixed" reduces over the 8 corners, "nocs2019" over the 3 coordinates of each corner.

    Returns:
        (...) IoU.
    """
    corners_a = posed_box_corners(rt_a, scales_a)
    corners_b = posed_box_corners(rt_b, scales_b)
    if method == "fixed":
        axis = -2
    elif method == "nocs2019":
        axis = -1
    else:
        raise ValueError(f"unknown corner IoU method {method!r} (expected 'fixed' or 'nocs2019')")
    return interval_box_iou(
        corners_a.min(axis=axis), corners_a.max(axis=axis), corners_b.min(axis=axis), corners_b.max(axis=axis)
    )


def box_iou(
    rt_a: np.ndarray, scales_a: np.ndarray, rt_b: np.ndarray, scales_b: np.ndarray, *, method: str
) -> np.ndarray:
    """3D IoU of posed NOCS boxes (no symmetry), broadcasting over leading axes.

    Args:
        rt_a, rt_b: (..., 4, 4) poses.
        scales_a, scales_b: (..., 3) NOCS box extents.
        method: one of ``IOU_METHODS``.
    """
    if method == "exact":
        # Lazy: the oriented-box IoU lives in geometry and is only needed by this protocol.
        from ..geometry.box_iou import oriented_box_iou

        return np.asarray(oriented_box_iou(rt_a, scales_a, rt_b, scales_b), dtype=np.float64)
    return corner_box_iou(rt_a, scales_a, rt_b, scales_b, method=method)


def symmetric_max_iou(
    pred_rts: np.ndarray,
    pred_scales: np.ndarray,
    gt_rts: np.ndarray,
    gt_scales: np.ndarray,
    symmetric: np.ndarray,
    *,
    method: str,
) -> np.ndarray:
    """IoU of N (prediction, ground truth) pairs, maximised over y rotations where ``symmetric``.

    All pairs go through one call of the box IoU, so a whole evaluation costs one batched call.

    Args:
        pred_rts, gt_rts: (N, 4, 4) poses.
        pred_scales, gt_scales: (N, 3) NOCS extents.
        symmetric: (N,) bool, whether the pair is symmetric about y (see ``symmetric_pair``).
        method: one of ``IOU_METHODS``.

    Returns:
        (N,) float64 IoU.
    """
    pred_rts = np.asarray(pred_rts, dtype=np.float64)
    gt_rts = np.asarray(gt_rts, dtype=np.float64)
    pred_scales = np.asarray(pred_scales, dtype=np.float64)
    gt_scales = np.asarray(gt_scales, dtype=np.float64)
    symmetric = np.asarray(symmetric, dtype=bool)
    n = len(symmetric)
    if n == 0:
        return np.zeros(0)
    rotations = symmetry_rotations()
    sym = np.flatnonzero(symmetric)
    # Pair k of the flat batch: the plain pairs first, then each symmetric pair once per rotation.
    owner = np.concatenate([np.arange(n), np.repeat(sym, len(rotations) - 1)])
    rts_a = np.concatenate([pred_rts, (pred_rts[sym, None] @ rotations[None, 1:]).reshape(-1, 4, 4)])
    ious = box_iou(rts_a, pred_scales[owner], gt_rts[owner], gt_scales[owner], method=method)
    best = ious[:n].copy()
    # The public code starts its running maximum at 0 and keeps it over NaN (Python's max).
    best[sym] = np.fmax(best[sym], 0.0)
    np.fmax.at(best, owner[n:], ious[n:])
    return best


def symmetric_pair(gt_class_ids: np.ndarray, gt_handle_visibility: np.ndarray) -> np.ndarray:
    """(G,) bool: whether a ground truth counts as symmetric about y for evaluation.

    Bottle, bowl and can always; a mug when its ``handle_visibility`` is 0.
    """
    ids = np.asarray(gt_class_ids).astype(np.int64)
    visible = np.asarray(gt_handle_visibility)
    return np.isin(ids, sorted(SYMMETRIC_CLASS_IDS)) | ((ids == MUG) & (visible == 0))
