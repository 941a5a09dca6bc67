"""Geometry of the annotation mode: the display's up axis, picking a depth point by a click ray, yaw.

viser cannot click point clouds, so a click is the browser's ray and the picked point is the
frame's back-projected depth point nearest the camera among those close to that ray (within a
tolerance that grows with the distance, as a pixel's footprint does).

Upright boxes are parameterised by a yaw about the up axis in a heading frame built from the up
vector alone (the same construction as ``SupportPlane.frame``'s default), so the number inputs
mean the same thing wherever the object stands.
"""

from __future__ import annotations

import numpy as np

from nocs_studio.geometry import make_transform, rotation_about_y


def up_vector(plane_normal: np.ndarray | None, camera_to_world: np.ndarray) -> np.ndarray:
    """(3,) unit world up: the support plane's normal, else minus the cameras' mean image-down (y) axis."""
    if plane_normal is not None:
        up = np.asarray(plane_normal, dtype=np.float64)
    else:
        up = -np.asarray(camera_to_world, dtype=np.float64)[:, :3, 1].mean(axis=0)
    return up / np.linalg.norm(up)


def rotation_to_z_up(up: np.ndarray) -> np.ndarray:
    """3x3 rotation taking world coordinates to the display's, where ``up`` becomes +z (viser's up)."""
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(up, z)
    sin, cos = np.linalg.norm(axis), float(np.dot(up, z))
    if sin < 1e-12:  # already up, or upside down: half a turn about x
        return np.eye(3) if cos > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / sin
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    angle = np.arctan2(sin, cos)
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross  # Rodrigues


def heading_frame(up: np.ndarray) -> np.ndarray:
    """3x3 world rotation whose columns are x, y = ``up``, z: the frame yaw is measured in."""
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    forward = np.eye(3)[int(np.argmin(np.abs(up)))]
    z = forward - np.dot(forward, up) * up
    z /= np.linalg.norm(z)
    return np.stack([np.cross(up, z), up, z], axis=1)


def yaw_of(rotation: np.ndarray, up: np.ndarray) -> float:
    """The yaw (radians, in (-pi, pi]) of an object rotation about ``up``: its x axis's heading.

    For an upright rotation ``upright_rotation(yaw_of(R, up), up) == R``; for a tilted one it is
    the heading of the x axis projected on the ground.
    """
    local = heading_frame(up).T @ np.asarray(rotation, dtype=np.float64)
    # upright: local = R_y(-yaw), whose x column is (cos yaw, 0, sin yaw)
    return float(np.arctan2(local[2, 0], local[0, 0]))


def upright_rotation(yaw_rad: float, up: np.ndarray) -> np.ndarray:
    """3x3 object-to-world rotation standing upright (object y along ``up``) at heading ``yaw_rad``."""
    return heading_frame(up) @ rotation_about_y(-float(yaw_rad))


def upright_pose(position: np.ndarray, yaw_rad: float, up: np.ndarray) -> np.ndarray:
    """4x4 rigid object-to-world transform of an upright box centred at ``position``."""
    return make_transform(upright_rotation(yaw_rad, up), np.asarray(position, dtype=np.float64))


def pick_along_ray(
    points: np.ndarray,
    origin: np.ndarray,
    direction: np.ndarray,
    *,
    tolerance_m: float = 0.004,
    tolerance_per_m: float = 0.008,
    surface_depth_m: float = 0.02,
) -> int | None:
    """The index of the point the ray meets on the first surface, or None when it passes near none.

    Args:
        points: (N, 3) points (the same frame as the ray).
        origin / direction: the ray (any length of direction).
        tolerance_m / tolerance_per_m: a point counts as on the ray when its distance to it is below
            ``tolerance_m + tolerance_per_m * t`` at distance ``t`` along the ray (a pixel at 640 px
            and 60 deg field of view covers about 1.6 mm per metre: several pixels' slack).
        surface_depth_m: points this far behind the first one met still belong to its surface.
    """
    points = np.asarray(points, dtype=np.float64)
    direction = np.asarray(direction, dtype=np.float64)
    direction = direction / np.linalg.norm(direction)
    offsets = points - np.asarray(origin, dtype=np.float64)
    along = offsets @ direction
    off_ray = np.linalg.norm(offsets - along[:, None] * direction, axis=1)
    near = np.flatnonzero((along > 0) & (off_ray < tolerance_m + tolerance_per_m * along))
    if near.size == 0:
        return None
    # the first surface along the ray, and on it the point nearest the ray (the clicked pixel itself,
    # not a neighbour that a surface slanting towards the camera brings a little closer)
    front = near[along[near] < along[near].min() + surface_depth_m]
    return int(front[np.argmin(off_ray[front])])
