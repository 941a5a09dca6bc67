"""Camera tracking and TSDF fusion of an RGB-D sequence (open3d's dense frame-to-model pipeline).

Each frame is tracked against a raycast of the model fused so far (``open3d.t.pipelines.slam``:
a voxel-block TSDF, point-to-plane multi-scale RGB-D odometry against the model's synthesised depth),
which drifts much less than frame-to-frame odometry. The raycast is taken from a constant-velocity
prediction of the new pose, so fast motion starts close to the answer, and the odometry's pose is
refined by point-to-plane ICP against the last frames' own points (``annotate.point_map``: the
TSDF raycast is biased by about a voxel). Frames without enough depth,
or whose tracking is implausible (low fitness, a jump), are not fused; they keep the predicted pose
and are flagged, so a partly broken sequence still yields a trajectory and a model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nocs_studio.frames import Frame, Sequence
from nocs_studio.geometry import Intrinsics, rotation_angle_deg

from .point_map import PointMap


@dataclass(frozen=True)
class TrackingSettings:
    """Parameters of tracking and fusion.

    Attributes:
        voxel_size_m: TSDF voxel size.
        truncation_voxels: TSDF truncation distance in voxels.
        depth_min_m / depth_max_m: depth range used.
        depth_diff_m: largest point distance that counts as a correspondence when tracking.
        min_valid_depth: frames with a smaller fraction of valid depth pixels are skipped.
        min_fitness: tracking results below this fitness are rejected (the frame is skipped).
        warn_fitness: below this fitness a frame is flagged as possible drift.
        warn_rmse_ratio: a frame whose inlier RMSE exceeds this multiple of the sequence's median is
            flagged as possible drift.
        max_step_m / max_step_deg: largest plausible camera motion between consecutive frames.
        block_count: voxel blocks the TSDF's hash map is first allocated for; it grows when full
            (measured: 40000, open3d's example value, preallocates about 1.8 GB; a tabletop scan
            at 6 mm voxels uses a few hundred).
        iterations: odometry iterations per pyramid level, coarse to fine (open3d's default,
            (6, 3, 1), stops short of convergence on a 3 cm step without a motion prior).
        refine_window: the last this many fused frames form the local map that each odometry
            pose is refined against by point-to-plane ICP (0: no refinement).
        refine_voxel_m: voxel size the map's clouds are thinned to.
        refine_source_voxel_m: voxel size the new frame's cloud is thinned to (sparser: faster).
        refine_distances_m: ICP correspondence distances, one ICP run each, coarse to fine.
    """

    voxel_size_m: float = 0.006
    truncation_voxels: float = 6.0
    depth_min_m: float = 0.1
    depth_max_m: float = 2.5
    depth_diff_m: float = 0.03
    min_valid_depth: float = 0.05
    min_fitness: float = 0.2
    warn_fitness: float = 0.5
    warn_rmse_ratio: float = 4.0
    max_step_m: float = 0.15
    max_step_deg: float = 20.0
    block_count: int = 2000
    iterations: tuple[int, ...] = (20, 10, 5)
    refine_window: int = 8
    refine_voxel_m: float = 0.005
    refine_source_voxel_m: float = 0.01
    refine_distances_m: tuple[float, ...] = (0.015,)


@dataclass(frozen=True)
class TrackingQuality:
    """Per-frame tracking quality, for display and for deciding which frames to trust.

    Attributes:
        fitness: (N,) fraction of the frame's points that found the model (1 for the first frame):
            from the ICP refinement (points within its last distance), or without refinement the
            odometry's fitness divided by the fraction of pixels with valid depth.
        inlier_rmse: (N,) RMS distance (metres) of those points from the refinement's ICP (0 for
            untracked frames); without refinement open3d's odometry ``inlier_rmse``, whose unit
            follows its point-to-plane residual, so compare it only relatively.
        tracked: (N,) whether the frame's pose comes from tracking (else it was predicted).
        warnings: one line per problem, naming the frame.
    """

    fitness: np.ndarray
    inlier_rmse: np.ndarray
    tracked: np.ndarray
    warnings: tuple[str, ...]


def _device():
    import open3d as o3d

    return o3d.core.Device("CPU:0")


def _intrinsics_tensor(intrinsics: Intrinsics):
    import open3d as o3d

    return o3d.core.Tensor(intrinsics.matrix, o3d.core.Dtype.Float64)


def _set_frame_images(slam_frame, frame: Frame) -> None:
    import open3d as o3d

    depth_mm = np.round(np.nan_to_num(frame.depth_m, nan=0.0) * 1000.0).clip(0, 65535).astype(np.uint16)
    slam_frame.set_data_from_image("depth", o3d.t.geometry.Image(o3d.core.Tensor(depth_mm)))
    color = np.ascontiguousarray(frame.rgb, dtype=np.uint8)  # open3d fuses (uint16 mm, uint8) or (float, float)
    slam_frame.set_data_from_image("color", o3d.t.geometry.Image(o3d.core.Tensor(color)))


def _valid_depth_fraction(frame: Frame, settings: TrackingSettings) -> float:
    depth = frame.depth_m
    return float(np.mean(np.isfinite(depth) & (depth > settings.depth_min_m) & (depth < settings.depth_max_m)))


class TsdfModel:
    """A growing TSDF model of the scene that frames are tracked against and fused into.

    Args:
        intrinsics: the sequence's camera.
        settings: tracking and fusion parameters.
        first_pose: camera-to-world pose of the first frame (the world frame's anchor).
    """

    def __init__(self, intrinsics: Intrinsics, settings: TrackingSettings, first_pose: np.ndarray):
        import open3d as o3d

        self.intrinsics = intrinsics
        self.settings = settings
        device = _device()
        k = _intrinsics_tensor(intrinsics)
        self._model = o3d.t.pipelines.slam.Model(
            settings.voxel_size_m, 16, settings.block_count, o3d.core.Tensor(first_pose), device
        )
        self._input = o3d.t.pipelines.slam.Frame(intrinsics.height, intrinsics.width, k, device)
        self._raycast = o3d.t.pipelines.slam.Frame(intrinsics.height, intrinsics.width, k, device)
        self._frames_fused = 0

    def fuse(self, index: int, frame: Frame, camera_to_world: np.ndarray) -> None:
        """Integrate a frame seen from ``camera_to_world``."""
        import open3d as o3d

        _set_frame_images(self._input, frame)
        self._model.update_frame_pose(index, o3d.core.Tensor(camera_to_world))
        self._model.integrate(self._input, 1000.0, self.settings.depth_max_m, self.settings.truncation_voxels)
        self._frames_fused += 1

    def track(self, frame: Frame, predicted_pose: np.ndarray, *, passes: int = 1) -> tuple[np.ndarray, float, float]:
        """Register a frame to a raycast of the model from ``predicted_pose``.

        Args:
            frame: the new frame.
            predicted_pose: the camera pose to raycast the model from (the odometry's start).
            passes: raycast again from the result and re-register this many times in all; a
                second pass helps when there is no motion prior (projective association from a
                pose a few centimetres off converges short of the answer).

        Returns:
            ``(camera_to_world, fitness (of all pixels), inlier_rmse)``.
        """
        import open3d as o3d

        s = self.settings
        criteria = [o3d.t.pipelines.odometry.OdometryConvergenceCriteria(n, 1e-6, 1e-6) for n in s.iterations]
        _set_frame_images(self._input, frame)
        pose = predicted_pose
        for _ in range(passes):
            self._model.update_frame_pose(self._model.frame_id, o3d.core.Tensor(pose))
            self._model.synthesize_model_frame(self._raycast, 1000.0, s.depth_min_m, s.depth_max_m,
                                               s.truncation_voxels, False)
            result = self._model.track_frame_to_model(self._input, self._raycast, 1000.0, s.depth_max_m,
                                                      s.depth_diff_m, o3d.t.pipelines.odometry.Method.PointToPlane,
                                                      criteria)
            pose = pose @ result.transformation.numpy()
        return pose, float(result.fitness), float(result.inlier_rmse)

    @property
    def frames_fused(self) -> int:
        """How many frames were integrated."""
        return self._frames_fused

    def _weight_threshold(self, weight_threshold: float | None) -> float:
        """The given threshold, else 3 frames' weight, or just under every fused frame's when fewer were fused.

        A voxel's weight counts the frames that saw it (open3d keeps the voxels above the
        threshold): at 3, a surface seen once is noise, but a one- or two-frame scene (a single
        frame annotated alone) would have no surface at all.
        """
        if weight_threshold is not None:
            return weight_threshold
        return 3.0 if self._frames_fused > 3 else max(0.5, self._frames_fused - 0.5)

    def point_cloud(self, *, weight_threshold: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(points, colors in [0, 1], normals)`` of the fused surface, world frame (see ``_weight_threshold``)."""
        cloud = self._model.extract_pointcloud(self._weight_threshold(weight_threshold))
        points = cloud.point.positions.numpy().astype(np.float64)
        colors = cloud.point.colors.numpy().astype(np.float64) if "colors" in cloud.point else np.zeros_like(points)
        normals = cloud.point.normals.numpy().astype(np.float64) if "normals" in cloud.point else np.zeros_like(points)
        return points, colors, normals

    def triangle_mesh(self, *, weight_threshold: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices (V, 3), triangles (T, 3))`` of the fused surface (marching cubes), world frame."""
        mesh = self._model.extract_trianglemesh(self._weight_threshold(weight_threshold))
        return mesh.vertex.positions.numpy().astype(np.float64), mesh.triangle.indices.numpy().astype(np.int64)


def _step_is_plausible(previous: np.ndarray, pose: np.ndarray, frames: int, settings: TrackingSettings) -> bool:
    """Whether the camera can have moved from ``previous`` to ``pose`` in ``frames`` frames."""
    step = np.linalg.norm(pose[:3, 3] - previous[:3, 3])
    turn = float(rotation_angle_deg(previous[:3, :3], pose[:3, :3]))
    return (bool(np.all(np.isfinite(pose))) and step <= settings.max_step_m * frames
            and turn <= settings.max_step_deg * frames)


def track_and_fuse(
    sequence: Sequence,
    *,
    settings: TrackingSettings = TrackingSettings(),
    known_poses: np.ndarray | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, TrackingQuality, TsdfModel, PointMap]:
    """Camera poses of every frame, the fused TSDF model and the measured points.

    Args:
        sequence: the frames.
        settings: tracking and fusion parameters.
        known_poses: (N, 4, 4) camera-to-world poses to fuse with instead of tracking.
        progress: called as ``progress(done, total)`` after each frame.

    Returns:
        ``(camera_to_world (N, 4, 4), quality, model, point_map)``; the world frame is the first frame's camera
        frame when tracking (or the known poses' frame).
    """
    import open3d as o3d

    # open3d warns on every pose update that is not frame i + 1; our raycasts from predictions are
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        return _track_and_fuse(sequence, settings, known_poses, progress)


def _track_and_fuse(
    sequence: Sequence,
    settings: TrackingSettings,
    known_poses: np.ndarray | None,
    progress: Callable[[int, int], None] | None,
) -> tuple[np.ndarray, TrackingQuality, TsdfModel, PointMap]:
    count = len(sequence)
    if count == 0:
        raise ValueError("the sequence has no frames")
    poses = np.zeros((count, 4, 4))
    fitness = np.zeros(count)
    rmse = np.zeros(count)
    tracked = np.zeros(count, dtype=bool)
    warnings: list[str] = []
    model: TsdfModel | None = None
    point_map = PointMap(settings)
    velocity = np.eye(4)
    has_prior = False  # whether ``velocity`` was measured (else it is a guess: no motion)
    last_good: int | None = None
    for i in range(count):
        frame = sequence[i]
        if model is None:
            first = np.eye(4) if known_poses is None else known_poses[i]
            model = TsdfModel(frame.intrinsics, settings, first)
        valid_fraction = _valid_depth_fraction(frame, settings)
        has_depth = valid_fraction >= settings.min_valid_depth
        if known_poses is not None:
            poses[i], tracked[i], fitness[i] = known_poses[i], True, 1.0
            if has_depth:
                model.fuse(i, frame, poses[i])
                point_map.add(frame, poses[i])
            else:
                warnings.append(f"frame {i} ({frame.frame_id}): too little valid depth; not fused")
        elif last_good is None:  # the first frame with depth anchors the world frame
            poses[i] = np.eye(4)
            if has_depth:
                model.fuse(i, frame, poses[i])
                point_map.add(frame, poses[i])
                tracked[i], fitness[i], last_good = True, 1.0, i
            else:
                warnings.append(f"frame {i} ({frame.frame_id}): too little valid depth; pose unknown")
        else:
            predicted = poses[i - 1] @ velocity
            if not has_depth:
                poses[i] = predicted
                warnings.append(f"frame {i} ({frame.frame_id}): too little valid depth; pose predicted, not fused")
            else:
                try:
                    pose, pixel_fitness, rmse[i] = model.track(frame, predicted, passes=1 if has_prior else 2)
                except RuntimeError:  # open3d: "Singular 6x6 linear system detected, tracking failed"
                    pose, pixel_fitness = predicted, 0.0
                fitness[i] = min(1.0, pixel_fitness / valid_fraction)
                if settings.refine_window > 0 and fitness[i] >= settings.min_fitness:
                    pose, fitness[i], rmse[i] = point_map.refine(frame, pose)
                plausible = _step_is_plausible(poses[last_good], pose, i - last_good, settings)
                if fitness[i] < settings.min_fitness or not plausible:
                    poses[i], has_prior = predicted, False
                    warnings.append(f"frame {i} ({frame.frame_id}): tracking lost (fitness {fitness[i]:.2f}); "
                                    "pose predicted, not fused")
                else:
                    poses[i], tracked[i], has_prior = pose, True, True
                    velocity = np.linalg.inv(poses[last_good]) @ pose
                    if i - last_good > 1:  # a gap: spread the motion over the frames it took
                        velocity = _fractional_motion(velocity, 1.0 / (i - last_good))
                    last_good = i
                    model.fuse(i, frame, pose)
                    point_map.add(frame, pose)
                    if fitness[i] < settings.warn_fitness:
                        warnings.append(f"frame {i} ({frame.frame_id}): weak tracking (fitness {fitness[i]:.2f}); "
                                        "possible drift")
        if progress is not None:
            progress(i + 1, count)
    if known_poses is None and last_good is None:
        warnings.append("no frame has enough depth to track")
    tracked_rmse = rmse[tracked & (rmse > 0)]
    if known_poses is None and tracked_rmse.size:
        median = float(np.median(tracked_rmse))
        spikes = np.flatnonzero(tracked & (rmse > settings.warn_rmse_ratio * median))
        warnings += [f"frame {i} ({sequence.frame_ids[i]}): tracking residual {rmse[i] / median:.1f} x the "
                     "sequence's median; possible drift" for i in spikes]
    return poses, TrackingQuality(fitness, rmse, tracked, tuple(warnings)), model, point_map


def _fractional_motion(motion: np.ndarray, fraction: float) -> np.ndarray:
    """The rigid motion ``motion ** fraction`` (same axis, a fraction of the angle and translation)."""
    from scipy.spatial.transform import Rotation

    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(Rotation.from_matrix(motion[:3, :3]).as_rotvec() * fraction).as_matrix()
    out[:3, 3] = motion[:3, 3] * fraction
    return out


def absolute_trajectory_error(estimated: np.ndarray, reference: np.ndarray) -> tuple[float, np.ndarray]:
    """ATE: RMSE of camera positions after the best rigid alignment of the estimate to the reference.

    Args:
        estimated: (N, 4, 4) estimated camera-to-world poses.
        reference: (N, 4, 4) true camera-to-world poses (any world frame).

    Returns:
        ``(rmse_m, alignment)``: the error and the 4x4 transform taking estimated world to reference world.
    """
    from scipy.spatial.transform import Rotation

    est = np.asarray(estimated)[:, :3, 3]
    ref = np.asarray(reference)[:, :3, 3]
    est_mean, ref_mean = est.mean(axis=0), ref.mean(axis=0)
    rotation, _ = Rotation.align_vectors(ref - ref_mean, est - est_mean)
    alignment = np.eye(4)
    alignment[:3, :3] = rotation.as_matrix()
    alignment[:3, 3] = ref_mean - rotation.apply(est_mean)
    aligned = rotation.apply(est) + alignment[:3, 3]
    return float(np.sqrt(np.mean(np.sum((aligned - ref) ** 2, axis=1)))), alignment
