"""``ObjectPose``: a category-level 6D pose plus size, in the NOCS ``RT`` convention."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .boxes import posed_box_corners
from .transforms import make_transform


@dataclass(frozen=True)
class ObjectPose:
    """Pose and size of one object in the camera frame.

    A NOCS point p in [0, 1]^3 maps to the camera point ``scale * rotation @ (p - 0.5) + translation``.

    Attributes:
        class_id: NOCS class id (see ``nocs_studio.categories``).
        rotation: (3, 3) proper rotation, object (NOCS) frame to camera frame.
        translation: (3,) metres, the NOCS centre in the camera frame.
        scale: metres per NOCS unit (the object's bounding-box diagonal).
        extents: (3,) NOCS-space box extents (``scales`` in the public files; norm 1 for GT).
        handle_visible: for mugs, whether the handle is visible (else the mug counts as symmetric).
    """

    class_id: int
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    extents: np.ndarray
    handle_visible: bool = True
    _rt: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        rotation = np.asarray(self.rotation, dtype=np.float64).reshape(3, 3)
        translation = np.asarray(self.translation, dtype=np.float64).reshape(3)
        extents = np.asarray(self.extents, dtype=np.float64).reshape(3)
        for name, value in (("rotation", rotation), ("translation", translation), ("extents", extents)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "class_id", int(self.class_id))
        object.__setattr__(self, "handle_visible", bool(self.handle_visible))
        rt = make_transform(rotation, translation, self.scale)
        rt.setflags(write=False)
        object.__setattr__(self, "_rt", rt)

    @property
    def rt(self) -> np.ndarray:
        """The 4x4 NOCS pose [[s R, t], [0, 0, 0, 1]] (read-only)."""
        return self._rt

    @property
    def size_m(self) -> np.ndarray:
        """Metric box size (3,) in metres: ``scale * extents``."""
        return self.scale * self.extents

    def corners(self) -> np.ndarray:
        """(8, 3) camera-frame corners of the object's box."""
        return posed_box_corners(self.rt, self.extents)

    @classmethod
    def from_rt(
        cls, class_id: int, rt: np.ndarray, extents: np.ndarray, handle_visible: bool = True
    ) -> ObjectPose:
        """Split a 4x4 ``RT`` into rotation, translation and scale (s = cbrt(det(sR))).

        Raises:
            ValueError: if the matrix is not a positive similarity transform.
        """
        rt = np.asarray(rt, dtype=np.float64)
        if rt.shape != (4, 4) or not np.all(np.isfinite(rt)):
            raise ValueError("RT must be a finite 4x4 matrix")
        det = np.linalg.det(rt[:3, :3])
        if det <= 0:
            raise ValueError(f"RT rotation block has determinant {det:.3g} (must be > 0)")
        scale = float(np.cbrt(det))
        return cls(class_id, rt[:3, :3] / scale, rt[:3, 3], scale, extents, handle_visible)
