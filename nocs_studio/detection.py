"""What the pipeline returns per object: ``Detection`` and the pose fit's ``FitReport``.

Kept free of torch so that readers of detections (the viewer, the results writer) do not load it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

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
class InstanceCrop:
    """One object's mask and NOCS map on a window of the image (at image resolution).

    A detection's paste is 0 outside a window around its box, so that window is all the pipeline
    keeps; ``full_mask`` / ``full_nocs`` expand it to the image when a reader wants (H, W) arrays.

    Attributes:
        offset: (row, col) of the window's top-left pixel in the image.
        image_shape: (H, W) of the image.
        mask: (h, w) bool mask on the window.
        nocs: (h, w, 3) float32 NOCS values in [0, 1] on the window, 0 outside ``mask``.
    """

    offset: tuple[int, int]
    image_shape: tuple[int, int]
    mask: np.ndarray = field(repr=False)
    nocs: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        (row, col), (height, width) = self.offset, self.image_shape
        h, w = self.mask.shape
        if self.nocs.shape != (h, w, 3):
            raise ValueError(f"nocs must be {(h, w, 3)} like the mask, got {self.nocs.shape}")
        if row < 0 or col < 0 or row + h > height or col + w > width:
            raise ValueError(f"a {h}x{w} window at {self.offset} does not fit a {height}x{width} image")

    @property
    def window(self) -> tuple[slice, slice]:
        """The (rows, cols) slices of the window in the image."""
        (row, col), (h, w) = self.offset, self.mask.shape
        return slice(row, row + h), slice(col, col + w)

    def full_mask(self) -> np.ndarray:
        """(H, W) bool mask of the whole image."""
        out = np.zeros(self.image_shape, dtype=bool)
        out[self.window] = self.mask
        return out

    def full_nocs(self) -> np.ndarray:
        """(H, W, 3) float32 NOCS map of the whole image, 0 outside the mask."""
        out = np.zeros((*self.image_shape, 3), dtype=np.float32)
        out[self.window] = self.nocs
        return out

    @classmethod
    def of_full(cls, mask: np.ndarray, nocs_map: np.ndarray) -> InstanceCrop:
        """The crop of full-size maps to the mask's bounding box (NOCS values outside the mask dropped)."""
        mask = np.asarray(mask, dtype=bool)
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        r0, r1 = (int(rows[0]), int(rows[-1]) + 1) if len(rows) else (0, 0)
        c0, c1 = (int(cols[0]), int(cols[-1]) + 1) if len(cols) else (0, 0)
        crop_mask = mask[r0:r1, c0:c1].copy()
        nocs = np.where(crop_mask[..., None], np.asarray(nocs_map)[r0:r1, c0:c1], 0).astype(np.float32)
        return cls((r0, c0), (int(mask.shape[0]), int(mask.shape[1])), crop_mask, nocs)


class Detection:
    """One detected object with its NOCS map and, when the fit worked, its pose and size.

    Immutable. Built either from full-size maps (``Detection(class_id, score, box_xyxy, mask,
    nocs_map, pose, fit)``) or, as the pipeline does, from an ``InstanceCrop``
    (``Detection.from_crop``); ``mask`` and ``nocs_map`` are then expanded to the image on first
    use (and kept), so readers that never ask for them never allocate them.

    Attributes:
        class_id: NOCS class id (1..6).
        score: class score in [0, 1].
        box_xyxy: (4,) float32 box (x1, y1, x2, y2) in pixels.
        mask: (H, W) bool instance mask.
        nocs_map: (H, W, 3) float32 NOCS map in [0, 1], 0 outside ``mask``.
        crop: the mask and NOCS map on a window around the object (``InstanceCrop``).
        pose: the fitted pose and size, or None when the fit failed (see ``fit.reason``).
        fit: the fit's report.
    """

    def __init__(self, class_id: int, score: float, box_xyxy: np.ndarray, mask: np.ndarray, nocs_map: np.ndarray,
                 pose: ObjectPose | None, fit: FitReport):
        self._set(class_id, score, box_xyxy, pose, fit, full=(mask, nocs_map), crop=None)

    @classmethod
    def from_crop(cls, class_id: int, score: float, box_xyxy: np.ndarray, crop: InstanceCrop,
                  pose: ObjectPose | None, fit: FitReport) -> Detection:
        """A detection whose mask and NOCS map are given on a window of the image only."""
        detection = cls.__new__(cls)
        detection._set(class_id, score, box_xyxy, pose, fit, full=None, crop=crop)
        return detection

    def _set(self, class_id, score, box_xyxy, pose, fit, *, full, crop) -> None:
        values = {"class_id": class_id, "score": score, "box_xyxy": box_xyxy, "pose": pose, "fit": fit,
                  "_full": full, "_crop": crop}
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def __setattr__(self, name, value):
        raise AttributeError(f"Detection is immutable: cannot set {name!r}")

    def __delattr__(self, name):
        raise AttributeError(f"Detection is immutable: cannot delete {name!r}")

    def __repr__(self) -> str:
        return (f"Detection(class_id={self.class_id}, score={self.score:.3f}, box_xyxy={np.asarray(self.box_xyxy)}, "
                f"posed={self.pose is not None})")

    @cached_property
    def mask(self) -> np.ndarray:
        """(H, W) bool instance mask."""
        return self._full[0] if self._full is not None else self._crop.full_mask()

    @cached_property
    def nocs_map(self) -> np.ndarray:
        """(H, W, 3) float32 NOCS map in [0, 1], 0 outside ``mask``."""
        return self._full[1] if self._full is not None else self._crop.full_nocs()

    @cached_property
    def crop(self) -> InstanceCrop:
        """The mask and NOCS map on a window around the object."""
        return self._crop if self._crop is not None else InstanceCrop.of_full(*self._full)

    @property
    def box_yxyx(self) -> np.ndarray:
        """(4,) int box (y1, x1, y2, x2), the public results' ``pred_bboxes`` layout."""
        x1, y1, x2, y2 = np.asarray(self.box_xyxy, dtype=np.float64)
        return np.array([int(np.floor(y1)), int(np.floor(x1)), int(np.ceil(y2)), int(np.ceil(x2))], np.int32)
