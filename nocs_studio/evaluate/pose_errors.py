"""Rotation (degrees) and translation (cm) errors between predicted and ground-truth poses.

As in the 2019 evaluation: each rotation block is divided by the cube root of its determinant (the
folded-in scale); for a symmetric pair the error is the angle between the two rotated y axes, else
the geodesic angle arccos((trace(R1 R2^T) - 1) / 2). Unlike the public code, the arccos argument is
clipped to [-1, 1] in every protocol: unclipped, rounding gives NaN, which passes every threshold
there.
"""

from __future__ import annotations

import numpy as np


def unit_rotations(rts: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation blocks of (..., 4, 4) poses divided by cbrt(det) (scale removed)."""
    blocks = np.asarray(rts, dtype=np.float64)[..., :3, :3]
    return blocks / np.cbrt(np.linalg.det(blocks))[..., None, None]


def rotation_error_deg(pred_rts: np.ndarray, gt_rts: np.ndarray, symmetric: np.ndarray) -> np.ndarray:
    """Rotation error in degrees, broadcasting poses (..., 4, 4) against each other.

    Args:
        pred_rts: (..., 4, 4) predicted poses.
        gt_rts: (..., 4, 4) ground-truth poses.
        symmetric: (...) bool, pairs whose object is symmetric about y (only the y axis counts).
    """
    r1 = unit_rotations(pred_rts)
    r2 = unit_rotations(gt_rts)
    y1, y2 = r1[..., :, 1], r2[..., :, 1]
    cos_y = np.sum(y1 * y2, axis=-1) / (np.linalg.norm(y1, axis=-1) * np.linalg.norm(y2, axis=-1))
    cos_full = (np.einsum("...ij,...ij->...", r1, r2) - 1.0) / 2.0
    cos = np.where(np.asarray(symmetric, dtype=bool), cos_y, cos_full)
    return np.arccos(np.clip(cos, -1.0, 1.0)) * 180.0 / np.pi


def translation_error_cm(pred_rts: np.ndarray, gt_rts: np.ndarray) -> np.ndarray:
    """Distance between the translations in cm, broadcasting (..., 4, 4) poses."""
    diff = np.asarray(pred_rts, dtype=np.float64)[..., :3, 3] - np.asarray(gt_rts, dtype=np.float64)[..., :3, 3]
    return np.linalg.norm(diff, axis=-1) * 100.0
