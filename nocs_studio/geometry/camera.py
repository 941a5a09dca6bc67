"""Pinhole camera model in the OpenCV convention (x right, y down, z forward, metres)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an image of ``width`` x ``height`` pixels.

    Pixel (u, v) has its centre at integer coordinates, as in OpenCV and the NOCS data.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_matrix(cls, k: np.ndarray, width: int, height: int) -> Intrinsics:
        """Intrinsics from a 3x3 camera matrix."""
        k = np.asarray(k, dtype=np.float64)
        return cls(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), int(width), int(height))

    def scaled(self, factor: float) -> Intrinsics:
        """Intrinsics of the same camera with the image resized by ``factor``.

        Pixel centres stay at integer coordinates: c' = (c + 0.5) * factor - 0.5.
        """
        return Intrinsics(
            self.fx * factor,
            self.fy * factor,
            (self.cx + 0.5) * factor - 0.5,
            (self.cy + 0.5) * factor - 0.5,
            int(round(self.width * factor)),
            int(round(self.height * factor)),
        )


CAMERA_INTRINSICS = Intrinsics(577.5, 577.5, 319.5, 239.5, 640, 480)
"""The synthetic CAMERA data's camera."""

REAL275_INTRINSICS = Intrinsics(591.0125, 590.16775, 322.525, 244.11084, 640, 480)
"""The REAL275 (and REAL train) capture camera."""


def backproject(
    depth_m: np.ndarray, intrinsics: Intrinsics, mask: np.ndarray | None = None
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Lift depth pixels to 3D points in the camera frame.

    Args:
        depth_m: (H, W) depth in metres; 0 (or non-finite) means no measurement.
        intrinsics: the camera.
        mask: optional (H, W) bool mask of the pixels to lift.

    Returns:
        ``(points, (rows, cols))``: (N, 3) float64 points of the valid pixels (mask and depth > 0)
        and their pixel indices, in row-major order.
    """
    depth_m = np.asarray(depth_m)
    valid = np.isfinite(depth_m) & (depth_m > 0)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    rows, cols = np.nonzero(valid)
    z = depth_m[rows, cols].astype(np.float64)
    x = (cols - intrinsics.cx) * z / intrinsics.fx
    y = (rows - intrinsics.cy) * z / intrinsics.fy
    return np.stack([x, y, z], axis=1), (rows, cols)


def backproject_image(depth_m: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """(H, W, 3) camera-frame point per pixel (rows where depth is 0 hold z = 0)."""
    h, w = depth_m.shape
    v, u = np.mgrid[0:h, 0:w]
    z = np.asarray(depth_m, dtype=np.float64)
    return np.stack([(u - intrinsics.cx) * z / intrinsics.fx, (v - intrinsics.cy) * z / intrinsics.fy, z], axis=-1)


def project(points: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Project (N, 3) camera-frame points to (N, 2) pixel coordinates (u, v).

    Points at or behind the camera (z <= 0) give non-finite coordinates.
    """
    points = np.asarray(points, dtype=np.float64)
    z = points[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        z_safe = np.where(z > 0, z, np.nan)
        u = intrinsics.fx * points[:, 0] / z_safe + intrinsics.cx
        v = intrinsics.fy * points[:, 1] / z_safe + intrinsics.cy
    return np.stack([u, v], axis=1)
