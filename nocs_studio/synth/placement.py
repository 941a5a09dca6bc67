"""Context-aware placement: find the support plane in a background's depth, stand objects on it.

The paper's point is that objects composited where they could physically be (resting on a
table, upright, at their real size) train better than objects floating anywhere; the
``floating_poses`` baseline is the non-context ablation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..categories import BOTTLE, CAN
from ..geometry import Intrinsics, ObjectPose, backproject_image, random_rotation, rotation_about_y
from .background import Background
from .render import pixel_rays
from .shapes import ShapeInstance

LYING_PROBABILITY: dict[int, float] = {BOTTLE: 0.05, CAN: 0.05}
"""Chance that an object of the class lies on its side instead of standing."""


@dataclass(frozen=True)
class SupportPlane:
    """A horizontal surface detected in a background.

    Attributes:
        plane: (4,) ``n . p + d = 0`` in the camera frame, n the unit upward normal, d > 0
            (the camera is above it).
        mask: (H, W) bool pixels where the background shows the free surface (plane inliers,
            largest connected region).
    """

    plane: np.ndarray
    mask: np.ndarray

    @property
    def normal(self) -> np.ndarray:
        """(3,) the unit upward normal."""
        return self.plane[:3]

    def height_of(self, points: np.ndarray) -> np.ndarray:
        """Signed height (metres) of camera-frame points above the plane."""
        return np.asarray(points) @ self.plane[:3] + self.plane[3]


def _fit_plane(points: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Least-squares plane (4,) through points, normal oriented along ``up``."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    normal = vt[-1] * (1.0 if vt[-1] @ up >= 0 else -1.0)
    return np.array([*normal, -normal @ centre])


def detect_support_plane(
    background: Background,
    *,
    seed: int = 0,
    distance_threshold_m: float = 0.008,
    max_tilt_deg: float = 25.0,
    min_share: float = 0.08,
    stride: int = 4,
    max_planes: int = 4,
) -> SupportPlane | None:
    """The highest large upward-facing plane below the camera (a table rather than the floor).

    Planes are segmented with open3d's RANSAC from the back-projected depth (every ``stride``-th
    pixel) one after another, removing each one's inliers. Those whose normal is within
    ``max_tilt_deg`` of the gravity estimate ``background.up``, that lie below the camera and
    hold at least ``min_share`` of the points are candidates; the one nearest the camera wins.
    It is refined by least squares on its inliers whose normals agree, with a shrinking
    threshold (which removes the bias of the table's edge and makes the result independent of
    the multi-threaded RANSAC's run-to-run jitter).

    Returns:
        The plane, or None if the depth shows no such plane.
    """
    import cv2
    import open3d as o3d

    depth = background.depth_m
    grid = backproject_image(depth, background.intrinsics)
    normals = background.surface_normals()
    valid = depth[::stride, ::stride].reshape(-1) > 0
    sample = grid[::stride, ::stride].reshape(-1, 3)[valid]
    sample_normals = normals[::stride, ::stride].reshape(-1, 3)[valid]
    cos_tilt = np.cos(np.radians(max_tilt_deg))
    up = np.asarray(background.up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    remaining, remaining_normals = sample, sample_normals
    candidates = []
    for _ in range(max_planes):
        if len(remaining) < max(100, min_share * len(sample)):
            break
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(remaining))
        o3d.utility.random.seed(seed)
        model, inliers = cloud.segment_plane(distance_threshold_m, 3, 500)
        model = np.asarray(model, dtype=np.float64)
        model /= np.linalg.norm(model[:3])
        if model[:3] @ up < 0:
            model = -model
        tilt = np.degrees(np.arccos(np.clip(model[:3] @ up, -1.0, 1.0)))
        inliers = np.asarray(inliers, dtype=np.int64)
        # inliers that face along the plane: a plane slicing through walls (a bin seen from
        # above) collects a ring of points within the threshold, but none of them faces up
        facing = int(np.count_nonzero(remaining_normals[inliers] @ model[:3] > cos_tilt))
        if tilt <= max_tilt_deg and model[3] > 0 and facing >= min_share * len(sample):
            candidates.append(model)
        keep = np.ones(len(remaining), dtype=bool)
        keep[inliers] = False
        remaining, remaining_normals = remaining[keep], remaining_normals[keep]
    if not candidates:
        return None
    plane = min(candidates, key=lambda m: m[3])
    for threshold in (1.0, 0.6, 0.4, 0.4):
        # near the plane and facing along it: drops the strip of the table's edge just below it
        near = (np.abs(sample @ plane[:3] + plane[3]) < threshold * distance_threshold_m) & (sample_normals @ plane[:3] > cos_tilt)
        if near.sum() < 3:
            return None
        plane = _fit_plane(sample[near], up)
    if plane[3] <= 0:
        return None
    full = (depth > 0) & (np.abs(grid @ plane[:3] + plane[3]) < distance_threshold_m) & (normals @ plane[:3] > cos_tilt)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(full.astype(np.uint8), connectivity=4)
    if count <= 1:
        return None
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return SupportPlane(plane, labels == largest)


def _basis_on_plane(normal: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose y column is ``normal`` (object y up maps to the plane's normal)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = helper - (helper @ normal) * normal
    x /= np.linalg.norm(x)
    z = np.cross(x, normal)
    return np.stack([x, normal, z], axis=1)


_SIDE = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 deg about z: lying on its side
_SIDE.setflags(write=False)


def resting_rotation(shape: ShapeInstance, normal: np.ndarray, rng: np.random.Generator, *, basis: np.ndarray | None = None) -> np.ndarray:
    """Upright with a random yaw about the plane normal; a bottle or can sometimes on its side.

    Args:
        basis: ``_basis_on_plane(normal)`` when the caller has it already (placement draws
            dozens of rotations per object on one plane; the basis is the same for all).
    """
    rotation = (_basis_on_plane(normal) if basis is None else basis) @ rotation_about_y(rng.uniform(0.0, 2.0 * np.pi))
    if rng.random() < LYING_PROBABILITY.get(shape.class_id, 0.0):
        rotation = rotation @ _SIDE
    return rotation


def _footprint_radius(shape: ShapeInstance, lying: bool) -> float:
    """Radius (metres) of the footprint of ``shape`` resting upright or on its side, any yaw.

    The yaw turns the object about the plane normal, which keeps every vertex's distance from
    that axis: the radius is the largest distance of a vertex from the object's up axis (y when
    upright, x when on its side, see ``_SIDE``).
    """
    vertices = np.asarray(shape.mesh.vertices, dtype=np.float64)
    across = vertices[:, [1, 2]] if lying else vertices[:, [0, 2]]
    return float(shape.scale_m * np.sqrt(np.einsum("ij,ij->i", across, across).max()))


def place_on_plane(
    shapes: list[ShapeInstance],
    support: SupportPlane,
    intrinsics: Intrinsics,
    rng: np.random.Generator,
    *,
    margin_m: float = 0.01,
    attempts: int = 60,
    min_depth_m: float = 0.3,
    foot_mask: np.ndarray | None = None,
) -> list[ObjectPose | None]:
    """Stand each shape on the support plane, inside the view, without overlaps.

    Each object gets an upright rotation with a random yaw (``resting_rotation``), its metric
    size (``shape.scale_m``) and a position whose footprint (the circle around its vertical
    axis that holds the whole object) lies on visible free plane pixels and keeps ``margin_m``
    from the footprints placed before; its lowest vertex touches the plane exactly.

    Args:
        foot_mask: (H, W) bool pixels where a footprint's centre may go (default: the support
            mask); the whole footprint must still lie on the support mask.

    Returns:
        One pose per shape, None where no free spot was found in ``attempts`` tries.
    """
    normal = support.normal
    basis = _basis_on_plane(normal)
    h, w = support.mask.shape
    mask_pixels = np.flatnonzero(support.mask if foot_mask is None else support.mask & foot_mask)
    rays = pixel_rays(intrinsics)
    angles = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
    ring = np.stack([np.cos(angles), np.zeros_like(angles), np.sin(angles)], axis=1) @ basis.T  # unit circle on the plane
    placed: list[tuple[np.ndarray, float]] = []
    poses: list[ObjectPose | None] = []
    for shape in shapes:
        pose = None
        # yaw-free footprint radii, upright and lying, shrunk by far more than rounding: a spot
        # they rule out is ruled out by the exact radius too, so most of the attempts (those that
        # overlap an object placed before) end before the mesh is turned
        bounds = {lying: _footprint_radius(shape, lying) * (1.0 - 1e-9) for lying in (False, True)}
        for _ in range(attempts if len(mask_pixels) else 0):
            rotation = resting_rotation(shape, normal, rng, basis=basis)
            ray = rays[mask_pixels[int(rng.integers(len(mask_pixels)))]]
            foot = ray * (-support.plane[3] / (ray @ normal))  # the pixel's ray meets the plane
            if foot[2] < min_depth_m:
                continue
            bound = bounds[bool(rotation[:, 0] @ normal > 0.5)]  # lying: the object's x axis points up
            if any(float(np.sqrt((foot - c) @ (foot - c))) < bound + r + margin_m - 1e-12 for c, r in placed):
                continue
            relative = shape.scale_m * np.asarray(shape.mesh.vertices) @ rotation.T
            heights = relative @ normal
            radius = float(np.linalg.norm(relative - np.outer(heights, normal), axis=1).max())
            if any(np.linalg.norm(foot - c) < radius + r + margin_m for c, r in placed):
                continue
            rim = foot + np.vstack([ring * radius, ring * radius * 0.5])
            u = np.round(intrinsics.fx * rim[:, 0] / rim[:, 2] + intrinsics.cx).astype(int)
            v = np.round(intrinsics.fy * rim[:, 1] / rim[:, 2] + intrinsics.cy).astype(int)
            if np.any(rim[:, 2] <= 0) or np.any((u < 0) | (u >= w) | (v < 0) | (v >= h)) or not support.mask[v, u].all():
                continue
            centre = foot - heights.min() * normal
            pose = ObjectPose(shape.class_id, rotation, centre, shape.scale_m, shape.extents)
            placed.append((foot, radius))
            break
        poses.append(pose)
    return poses


def floating_poses(
    shapes: list[ShapeInstance],
    intrinsics: Intrinsics,
    rng: np.random.Generator,
    *,
    depth_range_m: tuple[float, float] = (0.45, 1.3),
    attempts: int = 60,
) -> list[ObjectPose | None]:
    """The non-context baseline: random rotations and positions in the view, spheres not overlapping.

    Returns:
        One pose per shape (None where no free spot was found).
    """
    placed: list[tuple[np.ndarray, float]] = []
    poses: list[ObjectPose | None] = []
    for shape in shapes:
        radius = shape.scale_m / 2.0  # the bounding box's circumscribed sphere
        pose = None
        for _ in range(attempts):
            z = rng.uniform(*depth_range_m)
            u = rng.uniform(0.1, 0.9) * intrinsics.width
            v = rng.uniform(0.1, 0.9) * intrinsics.height
            centre = np.array([(u - intrinsics.cx) / intrinsics.fx * z, (v - intrinsics.cy) / intrinsics.fy * z, z])
            if z - radius < 0.2 or any(np.linalg.norm(centre - c) < radius + r for c, r in placed):
                continue
            pose = ObjectPose(shape.class_id, random_rotation(rng), centre, shape.scale_m, shape.extents)
            placed.append((centre, radius))
            break
        poses.append(pose)
    return poses
