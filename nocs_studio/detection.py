"""What the pipeline returns per object: ``Detection`` and the pose fit's ``FitReport``.

Kept free of torch so that readers of detections (the viewer, the results writer) do not load it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import ObjectPose


@dataclass(frozen=True)
class FitReport:
    """How the similarity fit of one detection went.

    Attributes:
        ok: True when a pose was fitted.
        reason: why the fit failed ("" when ``ok``).
        num_points: correspondences given to the fitter (mask pixels with depth > 0).
        inlier_ratio: fraction of them the final refit used (0 on failure).
        rms_residual_m: RMS 3D residual of the inliers, metres (NaN on failure).
        inlier_pixels: (K, 2) int32 (row, col) of the inlier pixels (empty on failure).
        time_s: wall time of the fit, seconds.
    """

    ok: bool
    reason: str = ""
    num_points: int = 0
    inlier_ratio: float = 0.0
    rms_residual_m: float = float("nan")
    inlier_pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int32), repr=False)
    time_s: float = 0.0


@dataclass(frozen=True)
class Detection:
    """One detected object with its NOCS map and, when the fit worked, its pose and size.

    Attributes:
        class_id: NOCS class id (1..6).
        score: class score in [0, 1].
        box_xyxy: (4,) float32 box (x1, y1, x2, y2) in pixels.
        mask: (H, W) bool instance mask.
        nocs_map: (H, W, 3) float32 NOCS map in [0, 1], 0 outside ``mask``.
        pose: the fitted pose and size, or None when the fit failed (see ``fit.reason``).
        fit: the fit's report.
    """

    class_id: int
    score: float
    box_xyxy: np.ndarray
    mask: np.ndarray
    nocs_map: np.ndarray
    pose: ObjectPose | None
    fit: FitReport

    @property
    def box_yxyx(self) -> np.ndarray:
        """(4,) int box (y1, x1, y2, x2), the public results' ``pred_bboxes`` layout."""
        x1, y1, x2, y2 = np.asarray(self.box_xyxy, dtype=np.float64)
        return np.array([int(np.floor(y1)), int(np.floor(x1)), int(np.ceil(y2)), int(np.ceil(x2))], np.int32)
