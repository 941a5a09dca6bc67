"""Per-image results pickles in the public NOCS format (what a detector writes, what eval reads)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
