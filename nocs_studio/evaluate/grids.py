"""Threshold grids and the reported metrics of the NOCS evaluation (the published full grids)."""

from __future__ import annotations

import numpy as np

IOU_THRESHOLDS = np.linspace(0.0, 1.0, 101)
"""3D IoU thresholds 0, 0.01, ..., 1 (``np.linspace``, as the public script passes them)."""

DEGREE_THRESHOLDS = np.array([*range(0, 61), 360], dtype=np.float64)
"""Rotation error thresholds in degrees: 0..60 step 1, then 360 ("no limit")."""

SHIFT_THRESHOLDS_CM = np.array([*(np.linspace(0.0, 1.0, 31) * 15.0), 100.0])
"""Translation error thresholds in cm: 0, 0.5, ..., 15, then 100 ("no limit")."""

for _grid in (IOU_THRESHOLDS, DEGREE_THRESHOLDS, SHIFT_THRESHOLDS_CM):
    _grid.setflags(write=False)

POSE_IOU_INDEX = 10
"""Index of IoU 0.1 in ``IOU_THRESHOLDS``: pose AP only uses the pairs matched at this threshold."""

SYMMETRY_STEPS = 20
"""Rotations about y (2 pi i / 20) over which a symmetric object's 3D IoU is maximised."""

METRIC_KEYS: tuple[str, ...] = (
    "3D25", "3D50", "3D75", "5deg2cm", "5deg5cm", "10deg2cm", "10deg5cm", "10deg10cm",
)
"""The reported metrics, AP in percent."""

METRIC_INDEX: dict[str, tuple[int, ...]] = {
    "3D25": (25,),
    "3D50": (50,),
    "3D75": (75,),
    "5deg2cm": (5, 4),
    "5deg5cm": (5, 10),
    "10deg2cm": (10, 4),
    "10deg5cm": (10, 10),
    "10deg10cm": (10, 20),
}
"""Where each metric lives: ``(iou_index,)`` into the IoU curve or ``(degree_index, shift_index)``."""
