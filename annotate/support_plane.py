"""The support plane (table top) of a fused scene, and the gravity direction it implies.

The table is found where the cameras look: the cloud is cut to a ball around the point nearest to
all the optical axes, so a floor or a wall that fills more of the scan does not win. open3d's RANSAC
(``segment_plane``) finds the plane, a least-squares fit to its inliers refines it, and the normal is
turned towards the cameras (a hand-held scan looks down on the table), which makes it "up".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SupportPlane:
    """A plane ``normal . x + offset = 0`` with ``normal`` pointing up (to the cameras' side).

    Attributes:
        normal: (3,) unit normal, up.
        offset: the plane's offset.
        inlier_count: cloud points within the RANSAC threshold.
        rms_m: RMS distance of those points to the plane.
    """

    normal: np.ndarray
    offset: float
    inlier_count: int
    rms_m: float

    @property
    def gravity(self) -> np.ndarray:
        """(3,) unit gravity direction (down): ``-normal``."""
        return -self.normal

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height of (N, 3) points above the plane."""
        return np.asarray(points, dtype=np.float64) @ self.normal + self.offset

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) points moved onto the plane along its normal."""
        points = np.asarray(points, dtype=np.float64)
        return points - self.height(points)[..., None] * self.normal

    def frame(self, origin: np.ndarray, *, forward: np.ndarray | None = None) -> np.ndarray:
        """4x4 plane-to-world transform: y up (the normal), origin on the plane under ``origin``.

        Args:
            origin: (3,) a world point; the frame's origin is its projection on the plane.
            forward: (3,) a direction whose projection on the plane becomes the frame's z axis
                (default: the world axis least aligned with the normal).
        """
        up = self.normal
        if forward is None:
            forward = np.eye(3)[int(np.argmin(np.abs(up)))]
        z = np.asarray(forward, dtype=np.float64) - np.dot(forward, up) * up
        z /= np.linalg.norm(z)
        x = np.cross(up, z)
        out = np.eye(4)
        out[:3, :3] = np.stack([x, up, z], axis=1)
        out[:3, 3] = self.project(np.asarray(origin, dtype=np.float64)[None])[0]
        return out


def view_target(camera_to_world: np.ndarray) -> np.ndarray:
    """(3,) the point nearest (least squares) to all cameras' optical axes: where the scan looks."""
    poses = np.asarray(camera_to_world, dtype=np.float64)
    centres = poses[:, :3, 3]
    axes = poses[:, :3, 2]
    projectors = np.eye(3)[None] - axes[:, :, None] * axes[:, None, :]
    a = projectors.sum(axis=0)
    b = np.einsum("nij,nj->i", projectors, centres)
    if np.linalg.cond(a) > 1e6:  # all axes parallel: no single point; look one metre ahead
        return centres.mean(axis=0) + axes.mean(axis=0)
    return np.linalg.solve(a, b)


def find_support_plane(
    points: np.ndarray,
    camera_to_world: np.ndarray,
    *,
    radius_m: float = 0.6,
    distance_m: float = 0.01,
    iterations: int = 1000,
    seed: int = 0,
) -> SupportPlane | None:
    """The support plane under what the cameras look at, or None when the cloud has no plane there.

    Args:
        points: (N, 3) fused scene cloud (world).
        camera_to_world: (F, 4, 4) the camera poses (to find the view target and "up").
        radius_m: the ball around the view target searched for the plane.
        distance_m: RANSAC inlier distance.
        iterations: RANSAC iterations.
        seed: RANSAC seed (the result is reproducible).
    """
    import open3d as o3d

    points = np.asarray(points, dtype=np.float64)
    target = view_target(camera_to_world)
    near = points[np.linalg.norm(points - target, axis=1) < radius_m]
    if len(near) < 100:
        near = points
    if len(near) < 3:
        return None
    o3d.utility.random.seed(seed)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(near))
    _, inlier_index = cloud.segment_plane(distance_m, 3, iterations)
    inliers = near[np.asarray(inlier_index)]
    if len(inliers) < 3:
        return None
    centre = inliers.mean(axis=0)
    normal = np.linalg.svd(inliers - centre, full_matrices=False)[2][-1]  # least-squares refinement
    cameras = np.asarray(camera_to_world)[:, :3, 3]
    if np.mean((cameras - centre) @ normal) < 0:
        normal = -normal
    offset = -float(normal @ centre)
    rms = float(np.sqrt(np.mean((inliers @ normal + offset) ** 2)))
    return SupportPlane(normal, offset, len(inliers), rms)
