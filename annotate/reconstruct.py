"""Reconstruction of a sequence: camera trajectory, fused scene, support plane and gravity.

The camera poses come from the sequence when it has them (a REAL275-style scan with poses, a
generated sequence), else from frame-to-model RGB-D tracking (``annotate.tracking``). Either way
the frames are fused into a TSDF (its surface points and mesh are the scene to look at) and their
measured points are merged into one thinned cloud, which is what objects are segmented, fitted and
refined against (the TSDF of a partial scan grows phantom surface behind occluding edges).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nocs_studio.frames import Sequence

from .support_plane import SupportPlane, find_support_plane
from .tracking import TrackingQuality, TrackingSettings, TsdfModel, track_and_fuse


@dataclass(frozen=True)
class Reconstruction:
    """A reconstructed sequence.

    Attributes:
        camera_to_world: (N, 4, 4) camera pose per frame.
        pose_source: ``"sequence"`` (the sequence's own poses) or ``"odometry"`` (tracked).
        quality: per-frame tracking quality and warnings.
        points: (M, 3) fused (TSDF) surface points, world frame.
        colors: (M, 3) their colours in [0, 1].
        normals: (M, 3) their normals.
        measured_points: (K, 3) the frames' own depth points in the world frame, merged and thinned
            (to ``TrackingSettings.refine_voxel_m``): the cloud to segment and fit objects in.
        measured_normals: (K, 3) their normals (zero where unknown).
        plane: the support plane, or None when none was found.
        model: the TSDF model (for ``scene_mesh``).
    """

    camera_to_world: np.ndarray
    pose_source: str
    quality: TrackingQuality
    points: np.ndarray
    colors: np.ndarray
    normals: np.ndarray
    measured_points: np.ndarray
    measured_normals: np.ndarray
    plane: SupportPlane | None
    model: TsdfModel

    @property
    def gravity(self) -> np.ndarray | None:
        """(3,) unit gravity direction in the world frame (down), when a support plane was found."""
        return None if self.plane is None else self.plane.gravity

    @property
    def warnings(self) -> tuple[str, ...]:
        """Tracking warnings, plus one when there is no support plane."""
        extra = () if self.plane is not None else ("no support plane found: gravity unknown",)
        return self.quality.warnings + extra

    def scene_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices, triangles)`` of the fused scene surface (marching cubes on the TSDF)."""
        return self.model.triangle_mesh()


def reconstruct(
    sequence: Sequence,
    *,
    settings: TrackingSettings = TrackingSettings(),
    use_sequence_poses: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> Reconstruction:
    """Track (or take) the camera poses, fuse the frames, and find the support plane.

    Args:
        sequence: the RGB-D frames.
        settings: tracking and fusion parameters.
        use_sequence_poses: take ``sequence.camera_to_world`` when present instead of tracking.
        progress: called as ``progress(done, total)`` after each frame.
    """
    known = sequence.camera_to_world if use_sequence_poses else None
    poses, quality, model, point_map = track_and_fuse(sequence, settings=settings, known_poses=known,
                                                      progress=progress)
    points, colors, normals = model.point_cloud()
    measured, measured_normals = point_map.measured_points()
    usable = poses[quality.tracked] if quality.tracked.any() else poses
    plane = find_support_plane(measured, usable) if len(measured) else None
    return Reconstruction(poses, "sequence" if known is not None else "odometry", quality, points, colors,
                          normals, measured, measured_normals, plane, model)
