"""A click's object in one depth image (a single-frame project): its scene points, split from touching neighbours.

On a single frame (``AnnotationSession`` with ``frame=``) the scene is that frame's depth, and
real tabletops are cluttered: a can stands in a bowl, a bottle touches a mug, a drill's tip
touches the mug behind it. ``init_objects.segment_object``'s 3D clustering joins whatever comes
within its cluster distance, and a real sensor smooths a jump between two objects into a ramp of
points that bridges them. So:

1. ``object_pixels``: the pixels above the support plane that are not on a border: the far pixel
   of a neighbour pair more than ``max(min_jump_m, jump_ratio * depth)`` apart (a jump), or a
   pixel whose surface the ray grazes (a ramp; no surface the camera sees well is so steep).
2. The 3D cluster under the click of those pixels' points (the ramps gone). When its footprint
   fits the class (``MAX_FOOTPRINT_M``), it is the object: a dark or shiny object whose depth
   comes in patches, or a camera whose body and lens meet at a jump, stays whole.
3. Else (a neighbour joined in) the click's region in the image: the border-free pixels
   connected to it (4-neighbours), with the regions across a hole of at most ``gap_px`` pixels
   (lost depth) that continue its depth without a jump. Objects that touch side by side at the
   same depth from this view still merge.

Only the scene points of the object (``AnnotationSession``: its initial box and refinement) are used.
"""

from __future__ import annotations

import numpy as np

from dataclasses import dataclass

from nocs_studio.categories import BOTTLE, BOWL, CAMERA, CAN, LAPTOP, MUG
from nocs_studio.geometry import Intrinsics, transform_points

from .init_objects import InitError, segment_object
from .support_plane import SupportPlane

MAX_FOOTPRINT_M = {BOTTLE: 0.2, BOWL: 0.4, CAMERA: 0.3, CAN: 0.18, LAPTOP: 0.55, MUG: 0.22}
"""The longest side (metres) of a class's footprint on the table, generously: a 3D cluster longer
than this holds a neighbour too (REAL275's and the generator's objects are well inside)."""


@dataclass(frozen=True)
class RegionSettings:
    """Parameters of ``object_pixels`` and ``click_region``.

    Attributes:
        min_height_m / max_height_m: the heights above the plane an object's pixels have
            (``init_objects.segment_object``'s).
        jump_ratio / min_jump_m: neighbours further apart in depth than the larger of
            ``min_jump_m`` and ``jump_ratio`` times their depth are on two surfaces (on RealSense
            frames at 0.6-0.9 m, neighbours on one surface differ by a few mm).
        min_cos: a pixel whose surface normal makes a cosine below this with its ray is on a ramp
            (grazing by more than 75 deg).
        normal_step: the surface normal is taken from the neighbours this many pixels away.
        reach: a click off every region (a hole, an edge) takes the region most of the region
            pixels within this many pixels belong to (else the smallest one around it: a bowl's floor).
        gap_px: the widest hole (no depth) regions of one object are joined across.
    """

    min_height_m: float = 0.012
    max_height_m: float = 0.6
    jump_ratio: float = 0.02
    min_jump_m: float = 0.01
    min_cos: float = 0.25
    normal_step: int = 2
    reach: int = 12
    gap_px: int = 6


def _camera_points(depth: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """(H, W, 3) camera-frame points of a depth map."""
    rows, cols = np.mgrid[0:depth.shape[0], 0:depth.shape[1]]
    return np.stack([(cols - intrinsics.cx) * depth / intrinsics.fx, (rows - intrinsics.cy) * depth / intrinsics.fy,
                     depth], axis=-1)


def _far_side_of_jumps(depth: np.ndarray, valid: np.ndarray, *, jump_ratio: float, min_jump_m: float) -> np.ndarray:
    """(H, W) bool: pixels on the far side of a depth jump with a 4-neighbour."""
    edge = np.zeros(depth.shape, dtype=bool)
    for axis in (0, 1):
        a = depth[:-1, :] if axis == 0 else depth[:, :-1]
        b = depth[1:, :] if axis == 0 else depth[:, 1:]
        both = (valid[:-1, :] & valid[1:, :]) if axis == 0 else (valid[:, :-1] & valid[:, 1:])
        threshold = np.maximum(min_jump_m, jump_ratio * np.minimum(a, b))
        b_far = both & (b - a > threshold)
        a_far = both & (a - b > threshold)
        if axis == 0:
            edge[1:, :] |= b_far
            edge[:-1, :] |= a_far
        else:
            edge[:, 1:] |= b_far
            edge[:, :-1] |= a_far
    return edge


def _grazing(camera: np.ndarray, valid: np.ndarray, *, min_cos: float, step: int = 2) -> np.ndarray:
    """(H, W) bool: pixels whose surface (from neighbours ``step`` apart) the ray meets at a grazing angle.

    A real sensor's depth ramps across an occluding edge over a few pixels (smoothed, or
    interpolated between the two surfaces) instead of jumping; the ramp is nearly parallel to the
    rays, which no surface the camera sees well is.
    """
    h, w = valid.shape
    out = np.zeros((h, w), dtype=bool)
    dx = camera[step:-step, 2 * step:] - camera[step:-step, :-2 * step]
    dy = camera[2 * step:, step:-step] - camera[:-2 * step, step:-step]
    normal = np.cross(dx, dy)
    ray = camera[step:-step, step:-step]
    both = (valid[step:-step, 2 * step:] & valid[step:-step, :-2 * step] & valid[2 * step:, step:-step]
            & valid[:-2 * step, step:-step] & valid[step:-step, step:-step])
    norms = np.linalg.norm(normal, axis=-1) * np.linalg.norm(ray, axis=-1)
    cos = np.abs(np.einsum("ijk,ijk->ij", normal, ray)) / np.where(norms > 0, norms, 1.0)
    out[step:-step, step:-step] = both & (cos < min_cos)
    return out


def object_pixels(depth_m: np.ndarray, intrinsics: Intrinsics, camera_to_world: np.ndarray, plane: SupportPlane,
                  settings: RegionSettings = RegionSettings()) -> np.ndarray:
    """(H, W) bool: the pixels above the support plane not on a border (a jump's far side, a ramp)."""
    depth = np.nan_to_num(np.asarray(depth_m, dtype=np.float64), nan=0.0)
    valid = depth > 0
    camera = _camera_points(depth, intrinsics)
    height = plane.height(transform_points(camera_to_world, camera.reshape(-1, 3))).reshape(depth.shape)
    above = valid & (height > settings.min_height_m) & (height < settings.max_height_m)
    allowed = above & ~_far_side_of_jumps(depth, valid, jump_ratio=settings.jump_ratio, min_jump_m=settings.min_jump_m)
    return allowed & ~_grazing(camera, valid, min_cos=settings.min_cos, step=settings.normal_step)


def click_region(u: float, v: float, depth_m: np.ndarray, allowed: np.ndarray,
                 settings: RegionSettings = RegionSettings(), *, accept=lambda mask: True) -> np.ndarray:
    """(H, W) bool: the region of ``allowed`` (``object_pixels``) clicked at pixel (u, v) (step 3 of the module docstring).

    ``accept(mask) -> bool`` decides whether a region across a hole may join (``_join_across_gaps``).

    Raises:
        InitError: no object pixels near the click.
    """
    import cv2

    h, w = allowed.shape
    _, labels = cv2.connectedComponents(allowed.astype(np.uint8), connectivity=4)
    col, row = int(round(u)), int(round(v))
    if not (0 <= col < w and 0 <= row < h):
        raise InitError(f"pixel ({u:.0f}, {v:.0f}) is outside the {w}x{h} image")
    chosen = int(labels[row, col])
    if chosen == 0:
        reach = settings.reach
        patch = labels[max(0, row - reach): row + reach + 1, max(0, col - reach): col + reach + 1]
        found = patch[patch > 0]
        chosen = int(np.bincount(found).argmax()) if found.size else _region_around(labels, col, row)
    if chosen == 0:
        raise InitError(f"nothing above the support plane at pixel ({u:.0f}, {v:.0f}): click on an object")
    depth = np.nan_to_num(np.asarray(depth_m, dtype=np.float64), nan=0.0)
    return _join_across_gaps(labels, chosen, depth, gap_px=settings.gap_px, jump_ratio=settings.jump_ratio,
                             min_jump_m=settings.min_jump_m, accept=accept)


def _join_across_gaps(labels: np.ndarray, chosen: int, depth: np.ndarray, *, gap_px: int, jump_ratio: float,
                      min_jump_m: float, accept) -> np.ndarray:
    """The chosen region with the regions across a hole of at most ``gap_px`` that continue its depth without a jump.

    A dark or shiny surface loses depth in speckles and patches, which split one object into many
    regions; across such a hole its two sides are at about the same depth. Across a border (a
    jump, a ramp) the two sides are at least a jump apart. But a neighbour at the same depth
    across a hole is no different, so each region joins only if ``accept(joined mask)`` (the
    object stays as small as its class).
    """
    import cv2
    from scipy.spatial import cKDTree

    region = labels == chosen
    if gap_px < 1:
        return region
    hole = depth <= 0
    step = np.ones((3, 3), np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * gap_px + 1, 2 * gap_px + 1))
    refused: set[int] = set()
    while True:
        reach = region.copy()  # grown through holes only: a strip of table between two objects is no hole
        for _ in range(gap_px):
            reach |= (cv2.dilate(reach.astype(np.uint8), step) > 0) & hole
        near = cv2.dilate(reach.astype(np.uint8), step) > 0
        outside = near & ~region & (labels > 0)
        if not outside.any():
            return region
        rim = region & ~(cv2.erode(region.astype(np.uint8), kernel, borderValue=1) > 0)
        rim_rows, rim_cols = np.nonzero(rim)
        tree = cKDTree(np.stack([rim_rows, rim_cols], axis=1))
        rows, cols = np.nonzero(outside)
        distance, nearest = tree.query(np.stack([rows, cols], axis=1), k=8, distance_upper_bound=gap_px)
        found = np.isfinite(distance)
        z = depth[rows, cols][:, None]
        z_rim = depth[rim_rows[np.where(found, nearest, 0)], rim_cols[np.where(found, nearest, 0)]]
        continues = found & (np.abs(z - z_rim) <= np.maximum(min_jump_m, jump_ratio * np.minimum(z, z_rim)))
        joined = [label for label in np.unique(labels[rows[continues.any(axis=1)], cols[continues.any(axis=1)]])
                  if label not in refused]
        grown = False
        for label in joined:  # one at a time: each must keep the object plausible on its own
            if accept(region | (labels == label)):
                region |= labels == label
                grown = True
            else:
                refused.add(int(label))
        if not grown:
            return region


def _region_around(labels: np.ndarray, col: int, row: int, *, min_pixels: int = 50) -> int:
    """The smallest region whose outline (convex hull) holds the pixel, or 0: a click into a bowl
    lands on its floor, as low as the table (``init_objects._cluster_over`` in 3D)."""
    import cv2

    best, best_area = 0, np.inf
    counts = np.bincount(labels.ravel())
    for label in np.flatnonzero(counts >= min_pixels):
        if label == 0:
            continue
        ys, xs = np.nonzero(labels == label)
        hull = cv2.convexHull(np.stack([xs, ys], axis=1).astype(np.int32))
        if cv2.pointPolygonTest(hull, (float(col), float(row)), False) >= 0:
            area = cv2.contourArea(hull)
            if area < best_area:
                best, best_area = int(label), area
    return best


def region_point_index(
    region: np.ndarray,
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    camera_to_world: np.ndarray,
    points: np.ndarray,
    *,
    distance_m: float = 0.005,
) -> np.ndarray:
    """Indices of the scene ``points`` (world) within ``distance_m`` of the region's lifted pixels.

    ``distance_m``: the scene cloud is thinned to 5 mm voxels (``TrackingSettings.refine_voxel_m``),
    whose points lie within that of the pixels they merge.
    """
    from scipy.spatial import cKDTree

    rows, cols = np.nonzero(region & (depth_m > 0))
    z = depth_m[rows, cols].astype(np.float64)
    camera = np.stack([(cols - intrinsics.cx) * z / intrinsics.fx, (rows - intrinsics.cy) * z / intrinsics.fy, z], 1)
    tree = cKDTree(transform_points(camera_to_world, camera))
    distance, _ = tree.query(np.asarray(points, dtype=np.float64), k=1, distance_upper_bound=distance_m)
    return np.flatnonzero(np.isfinite(distance))


def footprint_length(points: np.ndarray, plane: SupportPlane) -> float:
    """The longer side (metres) of the minimum-area rectangle around the points projected on the plane."""
    import cv2

    local = transform_points(np.linalg.inv(plane.frame(np.asarray(points).mean(axis=0))), points)
    (_, _), (a, b), _ = cv2.minAreaRect(local[:, [0, 2]].astype(np.float32))
    return float(max(a, b))


def single_frame_object_index(
    u: float,
    v: float,
    click: np.ndarray,
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    camera_to_world: np.ndarray,
    plane: SupportPlane,
    points: np.ndarray,
    class_id: int,
    settings: RegionSettings = RegionSettings(),
) -> tuple[np.ndarray, bool]:
    """Indices of the scene ``points`` of the object clicked at (u, v) of a frame (the module docstring's steps).

    Args:
        u / v: the clicked pixel.
        click: (3,) the world point under it (``init_objects.click_to_world``).
        depth_m / intrinsics / camera_to_world: the frame.
        plane: the support plane.
        points: (N, 3) the scene points (the frame's, thinned: ``Reconstruction.measured_points``).
        class_id: the object's class (``MAX_FOOTPRINT_M``).

    Returns:
        ``(index, cut)``: ``cut`` when the object's pixels reach the image border.

    Raises:
        InitError: no object at the click.
    """
    allowed = object_pixels(depth_m, intrinsics, camera_to_world, plane, settings)
    candidates = region_point_index(allowed, depth_m, intrinsics, camera_to_world, points)
    longest = MAX_FOOTPRINT_M.get(class_id, np.inf)
    index = None
    if len(candidates) >= 10:
        try:
            cluster = candidates[segment_object(points[candidates], click, plane)]
        except InitError:
            cluster = None
        if cluster is not None and footprint_length(points[cluster], plane) <= longest:
            index = cluster
    if index is None:
        world = transform_points(camera_to_world, _camera_points(np.nan_to_num(depth_m.astype(np.float64)), intrinsics))

        def fits(mask: np.ndarray) -> bool:
            return footprint_length(world[mask & (depth_m > 0)], plane) <= longest

        region = click_region(u, v, depth_m, allowed, settings, accept=fits)
        index = region_point_index(region, depth_m, intrinsics, camera_to_world, points)
    pixels = _project_mask(points[index], depth_m.shape, intrinsics, camera_to_world)
    cut = bool(pixels[0].any() or pixels[-1].any() or pixels[:, 0].any() or pixels[:, -1].any())
    return index, cut


def _project_mask(points: np.ndarray, shape: tuple[int, int], intrinsics: Intrinsics,
                  camera_to_world: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels the world points project to (within 2 pixels)."""
    import cv2

    camera = transform_points(np.linalg.inv(camera_to_world), points)
    mask = np.zeros(shape, np.uint8)
    if len(camera):
        z = np.maximum(camera[:, 2], 1e-9)
        cols = np.clip(np.round(intrinsics.fx * camera[:, 0] / z + intrinsics.cx), 0, shape[1] - 1).astype(int)
        rows = np.clip(np.round(intrinsics.fy * camera[:, 1] / z + intrinsics.cy), 0, shape[0] - 1).astype(int)
        mask[rows, cols] = 1
    return cv2.dilate(mask, np.ones((5, 5), np.uint8)) > 0
