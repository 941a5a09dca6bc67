"""The fused frames' own depth points in the world frame, for pose refinement and object fitting."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from nocs_studio.frames import Frame

if TYPE_CHECKING:
    from .tracking import TrackingSettings


class PointMap:
    """The fused frames' own depth points (world frame): all of them, thinned, and the last few.

    Two uses, both because the TSDF surface is not exact enough:

    - pose refinement: open3d's raycast of the TSDF is biased by about a voxel in depth (measured:
      +6 mm median at 6 mm voxels on a clean synthetic frame), which the projective odometry
      inherits as millimetres of error per step; point-to-plane ICP of the frame against the last
      few frames' points is not (measured: 0.05 mm from the true pose on a clean frame pair);
    - object fitting: a partial scan's TSDF grows phantom surface up to the truncation distance
      behind occluding edges (measured: 2-3 cm beyond the back of a box seen from one side).

    Args:
        settings: tracking settings (window, voxel, ICP distances).
    """

    def __init__(self, settings: TrackingSettings):
        import open3d as o3d

        self.settings = settings
        self._clouds: list = []
        self._target = None
        self._all = o3d.geometry.PointCloud()
        self._added = 0

    @staticmethod
    def _cloud(frame: Frame, settings: TrackingSettings, voxel_m: float, *, normals: bool):
        import open3d as o3d

        from nocs_studio.geometry import backproject_image

        depth = np.where(np.isfinite(frame.depth_m) & (frame.depth_m < settings.depth_max_m), frame.depth_m, 0.0)
        grid = backproject_image(depth, frame.intrinsics)
        valid = depth > settings.depth_min_m
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(grid[valid]))
        if normals:  # only the target's normals are used by point-to-plane ICP
            cloud.normals = o3d.utility.Vector3dVector(_image_normals(grid, valid, frame.intrinsics.fx)[valid])
        return cloud.voxel_down_sample(voxel_m)

    def add(self, frame: Frame, camera_to_world: np.ndarray) -> None:
        """Add a fused frame seen from ``camera_to_world``."""
        cloud = self._cloud(frame, self.settings, self.settings.refine_voxel_m, normals=True)
        cloud.transform(camera_to_world)
        self._clouds = (self._clouds + [cloud])[-max(1, self.settings.refine_window):]
        self._target = None
        self._all += cloud
        self._added += 1
        if self._added % 10 == 0:  # thin as it grows: averaging in a voxel also averages the noise
            self._all = self._all.voxel_down_sample(self.settings.refine_voxel_m)

    def measured_points(self) -> tuple[np.ndarray, np.ndarray]:
        """``(points, normals)``: all fused frames' points, thinned to ``refine_voxel_m``."""
        cloud = self._all.voxel_down_sample(self.settings.refine_voxel_m)
        normals = np.asarray(cloud.normals)
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        return np.asarray(cloud.points).copy(), np.where(length > 0, normals / np.maximum(length, 1e-12), 0.0)

    def refine(self, frame: Frame, camera_to_world: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Point-to-plane ICP of the frame against the last frames' points.

        Returns:
            ``(refined camera_to_world, fitness, inlier_rmse_m)``: the fraction of the frame's
            (thinned) points within the last ICP distance of the map, and their RMS distance.
        """
        import open3d as o3d

        if not self._clouds:
            return camera_to_world, 0.0, 0.0
        if self._target is None:
            self._target = o3d.geometry.PointCloud()
            for cloud in self._clouds:
                self._target += cloud
            self._target = self._target.voxel_down_sample(self.settings.refine_voxel_m)
        target = self._target
        source = self._cloud(frame, self.settings, self.settings.refine_source_voxel_m, normals=False)
        pose = camera_to_world
        estimation = o3d.pipelines.registration.TransformationEstimationPointToPlane()
        criteria = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=30)
        for distance in self.settings.refine_distances_m:
            result = o3d.pipelines.registration.registration_icp(source, target, distance, pose, estimation, criteria)
            pose = result.transformation
        return np.asarray(pose), float(result.fitness), float(result.inlier_rmse)


def _image_normals(grid: np.ndarray, valid: np.ndarray, fx: float) -> np.ndarray:
    """(H, W, 3) unit normals of an organised point grid from central differences, facing the camera.

    Cheaper than a KD-tree normal estimate by an order of magnitude. The differences span 1/64 of
    the image width each way (5 pixels at 320x240): one-pixel differences of noisy depth give
    normals noisy enough to make point-to-plane ICP drift (measured, 90 noisy frames at 320x240:
    11.5 mm drift with 1 pixel, 3.2 mm with 3, 2.1 mm with 5). Pixels whose neighbours lack
    depth or lie across a depth jump get the zero normal (no point-to-plane constraint).
    """
    k = max(1, round(grid.shape[1] / 64))
    du = np.zeros_like(grid)
    dv = np.zeros_like(grid)
    du[:, k:-k] = grid[:, 2 * k:] - grid[:, :-2 * k]
    dv[k:-k] = grid[2 * k:] - grid[:-2 * k]
    normals = np.cross(du, dv)
    length = np.linalg.norm(normals, axis=-1, keepdims=True)
    ok = np.zeros_like(valid)
    ok[k:-k, k:-k] = (valid[k:-k, k:-k] & valid[k:-k, 2 * k:] & valid[k:-k, :-2 * k]
                      & valid[2 * k:, k:-k] & valid[:-2 * k, k:-k])
    # a jump between neighbours (an occlusion edge) makes a meaningless normal
    depth = grid[..., 2]
    span = 3.0 * (2 * k * depth / fx)  # three times the flat footprint: slopes up to ~70 degrees pass
    ok &= (np.linalg.norm(du, axis=-1) < span) & (np.linalg.norm(dv, axis=-1) < span)
    normals = np.where(ok[..., None] & (length > 0), normals / np.maximum(length, 1e-12), 0.0)
    facing = np.sum(normals * grid, axis=-1) > 0
    normals[facing] *= -1
    return normals
