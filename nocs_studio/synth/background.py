"""``Background``: the RGB-D image that objects are composited into, with what is known about it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import Intrinsics, backproject_image
from .shading import Lighting


@dataclass(frozen=True)
class Background:
    """An RGB-D frame to render objects into (procedural or real).

    Attributes:
        rgb: (H, W, 3) uint8 sRGB.
        depth_m: (H, W) float32 metres, 0 where unknown (objects are drawn there).
        intrinsics: the camera.
        lighting: lights in the camera frame, used to shade objects and to cast their shadows.
        up: (3,) unit gravity-up estimate in the camera frame.
        normals: (H, W, 3) camera-frame unit normals, or None to estimate them from the depth.
        camera_to_world: (4, 4) pose of the camera in the scene, when known.
        name: where it came from (for messages and provenance).
        measured: the depth is a real sensor's (sensor noise is then added to the objects only).
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    intrinsics: Intrinsics
    lighting: Lighting
    up: np.ndarray
    normals: np.ndarray | None = None
    camera_to_world: np.ndarray | None = None
    name: str = ""
    measured: bool = False

    def surface_normals(self) -> np.ndarray:
        """(H, W, 3) camera-frame normals: the stored ones or ones estimated from the depth."""
        if self.normals is not None:
            return self.normals
        return normals_from_depth(self.depth_m, self.intrinsics)


def normals_from_depth(depth_m: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """(H, W, 3) unit normals facing the camera from central differences of the back-projected depth.

    Pixels without depth (or next to a hole) get the normal facing the camera (0, 0, -1).
    """
    points = backproject_image(depth_m, intrinsics)
    dx = np.zeros_like(points)
    dy = np.zeros_like(points)
    dx[:, 1:-1] = points[:, 2:] - points[:, :-2]
    dy[1:-1, :] = points[2:, :] - points[:-2, :]
    normals = np.cross(dy, dx)  # image x right, y down: dy x dx faces the camera
    length = np.linalg.norm(normals, axis=-1, keepdims=True)
    valid = depth_m > 0
    valid[:, 1:-1] &= (depth_m[:, 2:] > 0) & (depth_m[:, :-2] > 0)
    valid[1:-1, :] &= (depth_m[2:, :] > 0) & (depth_m[:-2, :] > 0)
    valid &= length[..., 0] > 0
    normals = np.where(valid[..., None], normals / np.maximum(length, 1e-12), [0.0, 0.0, -1.0])
    flip = np.einsum("hwc,hwc->hw", normals, points) > 0
    normals[flip] *= -1.0
    return normals.astype(np.float32)
