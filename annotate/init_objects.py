"""Object initialisation from a click: segment the points above the table, fit an upright box.

A click (a 3D point on the fused scene, or a pixel of a frame lifted through its depth) picks an
object. The scene points above the support plane near the click are clustered (open3d DBSCAN) and
the cluster under the click is the object. Its box is upright (y along the plane normal, standing on
the plane), with the yaw and the two horizontal extents from the footprint's minimum-area rectangle
(``cv2.minAreaRect`` of the points projected on the plane) and the height from the highest points.

A mug's box has its x along the handle (the canonical +x) when the handle is seen: its body is a
circle in the footprint, and the handle's points lie outside it. The rectangle alone gets a mug
wrong: a round body with a small handle has no clear longer side (measured on 12 reconstructions
of a generated 60-frame scan: the box's x extent 30-31 % short on 2, turned by 24 deg on one of
them, and a template refined from that box 70-170 deg wrong on some runs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nocs_studio.categories import MUG, is_symmetric
from nocs_studio.errors import NocsError
from nocs_studio.geometry import Intrinsics, make_transform, rotation_about_y, transform_points

from .support_plane import SupportPlane


class InitError(NocsError):
    """A click that does not pick an object (nothing above the table there)."""


@dataclass(frozen=True)
class BoxInit:
    """An upright box fitted to the points of a clicked object.

    Attributes:
        world_pose: 4x4 rigid box-to-world transform: box centre, y up (the plane normal), x along
            the footprint's longer side (for symmetric classes: yaw 0 in the plane's frame; a mug
            whose handle is seen: x towards the handle).
        size_m: (3,) extents along the box's x, y (height), z.
        point_index: indices (into the scene points) of the object's points.
        yaw_rad: rotation about the plane normal from the plane frame's x axis, in [0, pi) (a mug
            whose handle is seen: in [0, 2 pi), x towards the handle).
    """

    world_pose: np.ndarray
    size_m: np.ndarray
    point_index: np.ndarray
    yaw_rad: float


def click_to_world(
    u: float,
    v: float,
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    camera_to_world: np.ndarray,
    *,
    window: int = 5,
    reach: int = 12,
    nearest: int = 9,
) -> np.ndarray:
    """The world point under pixel (u, v) of a frame: the median valid depth in a small window.

    A click into a hole of the depth (a dark or shiny surface a real sensor misses) takes the
    depth of the ``nearest`` measured pixels within ``reach`` pixels instead: they most likely lie
    on the clicked object, which segmentation then finds whole.

    Raises:
        InitError: no valid depth around the pixel.
    """
    h, w = depth_m.shape
    col, row = int(round(u)), int(round(v))
    if not (0 <= col < w and 0 <= row < h):
        raise InitError(f"pixel ({u:.0f}, {v:.0f}) is outside the {w}x{h} image")
    half = window // 2
    patch = depth_m[max(0, row - half): row + half + 1, max(0, col - half): col + half + 1]
    valid = patch[np.isfinite(patch) & (patch > 0)]
    if valid.size == 0:
        top, left = max(0, row - reach), max(0, col - reach)
        patch = depth_m[top: row + reach + 1, left: col + reach + 1]
        rows, cols = np.nonzero(np.isfinite(patch) & (patch > 0))
        distance = np.hypot(rows + top - row, cols + left - col)
        order = np.argsort(distance)[:nearest]
        valid = patch[rows[order], cols[order]][distance[order] <= reach]
    if valid.size == 0:
        raise InitError(f"no depth at pixel ({u:.0f}, {v:.0f}) nor within {reach} px of it: click on a surface "
                        "the camera measured")
    z = float(np.median(valid))
    point = np.array([(u - intrinsics.cx) * z / intrinsics.fx, (v - intrinsics.cy) * z / intrinsics.fy, z])
    return transform_points(camera_to_world, point[None])[0]


def segment_object(
    points: np.ndarray,
    click: np.ndarray,
    plane: SupportPlane,
    *,
    radius_m: float = 0.3,
    min_height_m: float = 0.012,
    max_height_m: float = 0.6,
    cluster_distance_m: float = 0.012,
) -> np.ndarray:
    """Indices of the scene points of the object under ``click``.

    Args:
        points: (N, 3) scene points, world frame.
        click: (3,) the clicked world point (on or near the object).
        plane: the support plane the object stands on.
        radius_m: only points within this horizontal distance of the click are considered.
        min_height_m: points lower than this above the plane belong to the table.
        max_height_m: points higher than this are not on the table.
        cluster_distance_m: neighbouring points of one object are at most this far apart.

    Raises:
        InitError: no object points near the click.
    """
    import open3d as o3d

    points = np.asarray(points, dtype=np.float64)
    height = plane.height(points)
    horizontal = plane.project(points) - plane.project(np.asarray(click, dtype=np.float64)[None])[0]
    near = np.flatnonzero((height > min_height_m) & (height < max_height_m)
                          & (np.linalg.norm(horizontal, axis=1) < radius_m))
    if near.size < 10:
        raise InitError("no points above the support plane near the click")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[near]))
    labels = np.asarray(cloud.cluster_dbscan(cluster_distance_m, 5))
    # the cluster most of the clustered points around the click belong to: the nearest point alone
    # may be an isolated one (a bowl's inside bottom lies just above the table's height cut)
    distance = np.linalg.norm(points[near] - click, axis=1)
    around = (distance < distance.min() + 2 * cluster_distance_m) & (labels >= 0)
    if around.any():
        return near[labels == int(np.bincount(labels[around]).argmax())]
    chosen = _cluster_over(points[near], labels, click, plane)
    if chosen is None:
        raise InitError("the click is not on an object (the points above the table near it are isolated)")
    return near[labels == chosen]


def _cluster_over(points: np.ndarray, labels: np.ndarray, click: np.ndarray, plane: SupportPlane) -> int | None:
    """The smallest cluster whose footprint on the plane contains the click (a click into a bowl), or None."""
    import cv2

    frame = plane.frame(click)
    local = transform_points(np.linalg.inv(frame), points)[:, [0, 2]].astype(np.float32)
    best, best_area = None, np.inf
    for label in np.unique(labels[labels >= 0]):
        hull = cv2.convexHull(local[labels == label])
        if len(hull) >= 3 and cv2.pointPolygonTest(hull, (0.0, 0.0), False) >= 0:
            area = cv2.contourArea(hull)
            if area < best_area:
                best, best_area = int(label), area
    return best


def handle_direction(footprint: np.ndarray, *, min_points: int = 15, rounds: int = 8) -> np.ndarray | None:
    """The unit direction, in the footprint's plane, from a mug's axis to its handle; None when unseen.

    A circle is fitted to the footprint by least squares (Kasa's linear fit), then refitted to the
    points near it (within 2.5 median residuals, at least 3 mm), which drops the handle's points;
    the handle is the points well outside the body (beyond 15 % of its radius, 5 median residuals
    and 5 mm), all on one side of it. None also when most points are not near the circle (not a round body).

    Args:
        footprint: (N, 2) the object's points projected on the support plane.
        min_points: the fewest points outside the body that make a handle.
        rounds: refits of the circle.
    """
    footprint = np.asarray(footprint, dtype=np.float64)
    if len(footprint) < 3 * min_points:
        return None
    near = np.ones(len(footprint), dtype=bool)
    for _ in range(rounds):
        # |p - c|^2 = r^2 is linear in (c, r^2 - |c|^2)
        design = np.c_[2 * footprint[near], np.ones(int(near.sum()))]
        solution = np.linalg.lstsq(design, (footprint[near] ** 2).sum(axis=1), rcond=None)[0]
        centre = solution[:2]
        radius = float(np.sqrt(max(solution[2] + centre @ centre, 0.0)))
        residual = np.linalg.norm(footprint - centre, axis=1) - radius
        spread = float(np.median(np.abs(residual[near])))
        near = np.abs(residual) < max(0.003, 2.5 * spread)
        if near.sum() < 3 * min_points:
            return None
    # beyond the noise's tail too: on a coarse scan (2 mm median residual) the wall's noise
    # reaches 6-9 mm out on every side
    outside = residual > max(0.005, 0.15 * radius, 5 * spread)
    if near.sum() < 0.6 * len(footprint) or outside.sum() < min_points:
        return None  # not a round body, or no handle seen
    directions = footprint[outside] - centre
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    mean = directions.mean(axis=0)
    # one handle lies on one side; a box's corners stick out on all four
    return mean / np.linalg.norm(mean) if np.linalg.norm(mean) > 0.9 else None


def fit_upright_box(
    points: np.ndarray,
    plane: SupportPlane,
    *,
    normals: np.ndarray | None = None,
    class_id: int | None = None,
    top_percentile: float = 99.5,
    min_face_points: int = 15,
) -> tuple[np.ndarray, np.ndarray, float]:
    """An upright box standing on the plane around an object's points.

    Each face of the box is placed at the median of the points that lie on it (told by their
    normals), where the noise averages out; a face seen by too few points falls back to a trimmed
    extreme of all the points, which the depth noise biases outwards by a few millimetres
    (measured on the synthetic scan: 5-12 mm too large).

    Args:
        points: (N, 3) the object's points, world frame.
        plane: the support plane.
        normals: (N, 3) their outward (camera-facing) normals, zero where unknown; without them
            every face uses the trimmed extreme.
        class_id: for a class symmetric about y (bottle, bowl, can) the yaw is meaningless: it is
            snapped to 0 and the two horizontal extents made equal; a mug's x is towards its
            handle (``handle_direction``) when the handle is seen.
        top_percentile: the fallback face position: this percentile of the points' heights, or
            of their positions along a horizontal box axis (robust to stray points).
        min_face_points: the fewest points on a face for its median to be used.

    Returns:
        ``(world_pose 4x4, size_m (3,), yaw_rad)``.
    """
    import cv2

    points = np.asarray(points, dtype=np.float64)
    centroid = points.mean(axis=0)
    frame = plane.frame(centroid)  # plane-to-world, y up, origin on the plane under the object
    local = transform_points(np.linalg.inv(frame), points)
    footprint = local[:, [0, 2]].astype(np.float32)
    rect = cv2.minAreaRect(footprint)
    corners = cv2.boxPoints(rect).astype(np.float64)  # read the sides from the corners: no angle conventions
    sides = np.stack([corners[1] - corners[0], corners[2] - corners[1]])
    long_side = sides[int(np.argmax(np.linalg.norm(sides, axis=1)))]
    # the box x axis runs along the longer side, at angle ``yaw`` from the frame's x towards its z;
    # R_y(a) maps x to (cos a, 0, -sin a), so that axis is R_y(-yaw) x
    yaw = float(np.mod(np.arctan2(long_side[1], long_side[0]), np.pi))
    handle = handle_direction(footprint) if class_id == MUG else None
    if handle is not None:
        yaw = float(np.mod(np.arctan2(handle[1], handle[0]), 2 * np.pi))
    # the faces along the rectangle's axes: the rectangle itself hugs the noise's outer tail
    axis_x = np.array([np.cos(yaw), np.sin(yaw)])
    axis_z = np.array([-np.sin(yaw), np.cos(yaw)])
    local_normals = None if normals is None else np.asarray(normals, dtype=np.float64) @ frame[:3, :3]

    def face(position: np.ndarray, normal_along: np.ndarray | None, sign: float) -> float:
        extreme = float(np.percentile(position, top_percentile if sign > 0 else 100.0 - top_percentile))
        if normal_along is not None:
            # only points near the extreme: a concave object (a bowl's inside, a mug's inner wall)
            # has surfaces facing the same way deep inside it
            span = float(np.ptp(position))
            on_face = (sign * normal_along > 0.8) & (np.abs(position - extreme) < max(0.01, 0.15 * span))
            if on_face.sum() >= min_face_points:
                return float(np.median(position[on_face]))
        return extreme

    extents = []
    for axis in (axis_x, axis_z):
        position = footprint @ axis
        along = None if local_normals is None else local_normals[:, [0, 2]] @ axis
        extents.append((face(position, along, -1.0), face(position, along, 1.0)))
    (lo_x, hi_x), (lo_z, hi_z) = extents
    w, d = hi_x - lo_x, hi_z - lo_z
    cx, cz = (lo_x + hi_x) / 2 * axis_x + (lo_z + hi_z) / 2 * axis_z
    if d > w and handle is None:  # the faces moved the longer side: keep x along it
        w, d, yaw = d, w, float(np.mod(yaw + np.pi / 2, np.pi))
    height = face(local[:, 1], None if local_normals is None else local_normals[:, 1], 1.0)
    size = np.array([w, height, d], dtype=np.float64)
    if class_id is not None and is_symmetric(class_id):
        yaw = 0.0
        size[0] = size[2] = (w + d) / 2
    box_in_plane = make_transform(rotation_about_y(-yaw), [cx, height / 2, cz])
    return frame @ box_in_plane, size, yaw


def init_box_from_click(
    points: np.ndarray,
    click: np.ndarray,
    plane: SupportPlane,
    *,
    normals: np.ndarray | None = None,
    class_id: int | None = None,
    radius_m: float = 0.3,
    min_height_m: float = 0.012,
    cluster_distance_m: float = 0.012,
) -> BoxInit:
    """Segment the object under a click and fit its upright box (see the module docstring).

    Args:
        points: (N, 3) the scene points (``Reconstruction.measured_points``).
        click: (3,) the clicked world point.
        plane: the support plane.
        normals: (N, 3) the points' normals (``Reconstruction.measured_normals``): with them each
            box face sits at the median of its points instead of at the noisy extreme.
        class_id: the object's class, when known (symmetric classes get yaw 0, equal x/z extents).
        radius_m / min_height_m / cluster_distance_m: see ``segment_object``.

    Raises:
        InitError: no object under the click.
    """
    index = segment_object(points, click, plane, radius_m=radius_m, min_height_m=min_height_m,
                           cluster_distance_m=cluster_distance_m)
    object_normals = None if normals is None else np.asarray(normals)[index]
    pose, size, yaw = fit_upright_box(np.asarray(points)[index], plane, normals=object_normals, class_id=class_id)
    return BoxInit(pose, size, index, yaw)
