"""Evaluation of category-level pose and size: errors, 3D IoU, matching, AP, protocols, reports.

``evaluate(results, protocol=...)`` scores per-image results (``nocs_studio.io.results``) over the
full threshold grids of the 2019 NOCS evaluation and returns an ``EvalReport`` (curves, metrics,
table, JSON dict, plots). Protocols: ``exact`` (oriented-box 3D IoU, the default), ``fixed``
(axis-aligned boxes around the posed corners) and ``nocs2019`` (the public code's numbers, its IoU
quirk included); see ``protocols`` for what all three share.
"""

from __future__ import annotations

from .ap import average_precision
from .grids import (
    DEGREE_THRESHOLDS,
    IOU_THRESHOLDS,
    METRIC_INDEX,
    METRIC_KEYS,
    POSE_IOU_INDEX,
    SHIFT_THRESHOLDS_CM,
    SYMMETRY_STEPS,
)
from .iou import IOU_METHODS, box_iou, corner_box_iou, symmetric_max_iou, symmetric_pair, symmetry_rotations
from .matching import match_by_iou, match_by_pose
from .pose_errors import rotation_error_deg, translation_error_cm, unit_rotations
from .protocols import PROTOCOLS, evaluate
from .report import EvalReport

__all__ = [
    "DEGREE_THRESHOLDS",
    "IOU_METHODS",
    "IOU_THRESHOLDS",
    "METRIC_INDEX",
    "METRIC_KEYS",
    "POSE_IOU_INDEX",
    "PROTOCOLS",
    "SHIFT_THRESHOLDS_CM",
    "SYMMETRY_STEPS",
    "EvalReport",
    "average_precision",
    "box_iou",
    "corner_box_iou",
    "evaluate",
    "match_by_iou",
    "match_by_pose",
    "rotation_error_deg",
    "symmetric_max_iou",
    "symmetric_pair",
    "symmetry_rotations",
    "translation_error_cm",
    "unit_rotations",
]
