"""Per-detection 3D points: the observed points split into fit inliers and outliers, and the
predicted NOCS shape (the NOCS map's values mapped through the fitted pose) in the camera frame.

Where both agree the shape lies on the observed surface; where the network's NOCS is wrong the
shape bends away from it, which is what one looks for when a pose is off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nocs_studio.frames import Frame
from nocs_studio.geometry import backproject, transform_points
from nocs_studio.overlays import nocs_to_rgb

from .predictions import PredictedObject

INLIER_COLOR = (40, 200, 60)
OUTLIER_COLOR = (230, 40, 40)


@dataclass(frozen=True)
class ObjectCloud:
    """One detection's points (float32, camera frame).

    Attributes:
        observed: (N, 3) back-projected points of the mask with depth.
        inlier: (N,) bool, the fit kept the point (None when the detection carries no fit).
        shape: (M, 3) the NOCS map's points (every mask pixel, depth or not) under the pose:
            ``rt @ (nocs - 0.5)``.
        shape_colors: (M, 3) uint8 NOCS colours of ``shape``.
    """

    observed: np.ndarray
    inlier: np.ndarray | None
    shape: np.ndarray
    shape_colors: np.ndarray

    @property
    def fit_colors(self) -> np.ndarray:
        """(N, 3) uint8: inliers green, outliers red (grey without a fit)."""
        if self.inlier is None:
            return np.full((len(self.observed), 3), 160, np.uint8)
        return np.where(self.inlier[:, None], np.array(INLIER_COLOR, np.uint8), np.array(OUTLIER_COLOR, np.uint8))


def object_cloud(frame: Frame, obj: PredictedObject, *, point_budget: int = 3000) -> ObjectCloud | None:
    """The detection's points, every k-th mask pixel within ``point_budget``; None without mask and NOCS."""
    if obj.mask is None or obj.nocs is None:
        return None
    observed, (rows, cols) = backproject(frame.depth_m, frame.intrinsics, obj.mask)
    inlier = None
    if obj.inlier_pixels is not None:
        marked = np.zeros(obj.mask.shape, dtype=bool)
        if len(obj.inlier_pixels):
            marked[obj.inlier_pixels[:, 0], obj.inlier_pixels[:, 1]] = True
        inlier = marked[rows, cols]
    step = max(1, -(-len(observed) // point_budget))
    # The shape needs no depth: every mask pixel has a predicted NOCS value.
    mask_rows, mask_cols = np.nonzero(obj.mask)
    shape_step = max(1, -(-len(mask_rows) // point_budget))
    nocs = np.asarray(obj.nocs[mask_rows[::shape_step], mask_cols[::shape_step]], dtype=np.float64)
    shape = transform_points(obj.rt, nocs - 0.5) if len(nocs) else np.zeros((0, 3))
    return ObjectCloud(
        observed=observed[::step].astype(np.float32),
        inlier=None if inlier is None else inlier[::step],
        shape=shape.astype(np.float32),
        shape_colors=nocs_to_rgb(nocs.astype(np.float32)),
    )
