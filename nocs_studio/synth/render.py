"""Raycast rendering of posed shapes into an RGB-D background (open3d ``RaycastingScene``, CPU).

One ray per pixel centre gives exact labels: z-depth, instance ids, and NOCS coordinates
interpolated with the hit's barycentric coordinates from the per-vertex NOCS values. Colour is
shaded (``shading``) with shadow rays, composited with the background by a depth test, and
optionally supersampled with extra rays per pixel (labels stay those of the pixel centre).

Per frame, work is spent only where the objects change the image: camera rays inside the
hulls of the objects' projected vertices, shadow rays only for the lights a surface faces (all
lights in one open3d call), one per 2x2 block of a surface (``SHADOW_STEP``) and, on the
background, only from pixels the objects can shadow; the rest of the colour image is the
background's bytes. The objects' scene is rebuilt every frame (no cached
scene: ``annotate.render_labels`` keeps its own for sequences that reuse one).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..categories import MUG
from ..geometry import Intrinsics, ObjectPose, project, transform_points
from .background import Background
from .materials import Material
from .raycasting import cast, new_scene, packed_rays
from .sensor_noise import surface_dropout
from .shading import Lighting, blocked_lights, facing_lights, linear_from_srgb, shade, shadow_ratio, srgb_from_linear
from .shapes import ShapeInstance

HANDLE_MIN_PIXELS = 10
HANDLE_MIN_FRACTION = 0.01
"""A mug's handle counts as visible with at least this many pixels and this share of the mug's."""


@dataclass(frozen=True)
class SceneObject:
    """A shape posed in the camera frame.

    Attributes:
        shape: the model (NOCS - 0.5 units).
        pose: its pose; ``pose.scale`` is normally ``shape.scale_m`` (metres per NOCS unit).
        material: the finish of each of the shape's parts.
        instance_id: the id written into the instance mask (1-based).
    """

    shape: ShapeInstance
    pose: ObjectPose
    material: Material
    instance_id: int


@dataclass(frozen=True)
class Rendering:
    """A rendered frame; object labels are exact, the colour is shaded and composited.

    Attributes:
        rgb: (H, W, 3) uint8 sRGB, objects over the background.
        depth_m: (H, W) float32 composed depth (background and objects), 0 where unknown.
        object_depth_m: (H, W) float32 depth of the visible objects only, 0 elsewhere.
        instance_ids: (H, W) int32 instance id of the visible object, 0 elsewhere.
        nocs: (H, W, 3) float32 NOCS coordinates of the visible objects, 0 elsewhere.
        normals: (H, W, 3) float32 camera-frame shading normals of the objects, 0 elsewhere.
        depth_dropout: (H, W) float32 the materials' chance of missing depth in a real sensor
            (glass, screens).
        surface_holes: (H, W) float32 the chance of missing depth on dark and glossy surfaces
            (``sensor_noise.surface_dropout``).
        handle_pixels: instance id -> visible handle pixels (mugs only).
        pixel_counts: instance id -> visible pixels.
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    object_depth_m: np.ndarray
    instance_ids: np.ndarray
    nocs: np.ndarray
    normals: np.ndarray
    depth_dropout: np.ndarray
    surface_holes: np.ndarray
    handle_pixels: dict[int, int]
    pixel_counts: dict[int, int]

    def handle_visible(self, instance_id: int) -> bool:
        """Whether a mug's handle shows (``HANDLE_MIN_PIXELS`` and ``HANDLE_MIN_FRACTION``)."""
        handle = self.handle_pixels.get(instance_id, 0)
        total = self.pixel_counts.get(instance_id, 0)
        return handle >= HANDLE_MIN_PIXELS and handle >= HANDLE_MIN_FRACTION * total


def pixel_rays(intrinsics: Intrinsics, offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """(H * W, 3) ray directions with z = 1 through the pixels (row-major), shifted by ``offset``.

    With z = 1 a ray's hit distance is the z-depth (open3d measures it in direction lengths).
    The array is cached per camera and read-only (every frame of a dataset shares it).
    """
    return _pixel_rays(intrinsics, (float(offset[0]), float(offset[1])))


@lru_cache(maxsize=16)
def _pixel_rays(intrinsics: Intrinsics, offset: tuple[float, float]) -> np.ndarray:
    v, u = np.mgrid[0 : intrinsics.height, 0 : intrinsics.width].astype(np.float64)
    x = (u.ravel() + offset[0] - intrinsics.cx) / intrinsics.fx
    y = (v.ravel() + offset[1] - intrinsics.cy) / intrinsics.fy
    rays = np.stack([x, y, np.ones_like(x)], axis=1)
    rays.setflags(write=False)
    return rays


@dataclass
class _Samples:
    """Surface samples of the rays that hit an object (flat arrays over those rays).

    Attributes:
        index: (K,) flat pixel index of each hit, ascending.
        depth: (K,) float32 z-depth.
        object_index: (K,) index into the scene's objects.
        nocs, normals, color: (K, 3) NOCS coordinates, camera-frame shading normals, linear RGB.
        dropout: (K,) the material's chance of missing sensor depth.
        holes: (K,) the chance of missing depth on a dark or glossy surface.
        handle: (K,) bool, on a mug's handle.
    """

    index: np.ndarray
    depth: np.ndarray
    object_index: np.ndarray
    nocs: np.ndarray
    normals: np.ndarray
    color: np.ndarray
    dropout: np.ndarray
    holes: np.ndarray
    handle: np.ndarray


class _ObjectScene:
    """The objects of a frame in an open3d raycasting scene, with their per-face attributes."""

    def __init__(self, objects: list[SceneObject]):
        import open3d as o3d

        self.objects = objects
        self.scene = new_scene()
        self.vertices: list[np.ndarray] = []  # per object, (V, 3) float32 in the camera frame
        table: dict[int, int] = {}
        for index, obj in enumerate(objects):
            vertices = transform_points(obj.pose.rt, obj.shape.mesh.vertices).astype(np.float32)
            self.vertices.append(vertices)
            faces = np.asarray(obj.shape.mesh.faces, dtype=np.uint32)
            gid = self.scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(faces))
            table[int(gid)] = index
        self._object_of_geometry = np.full(max(table, default=-1) + 1, -1, dtype=np.int64)
        self._object_of_geometry[list(table)] = list(table.values())

    def trace(self, rays: np.ndarray, lighting: Lighting, pixels: np.ndarray, size: tuple[int, int]) -> _Samples:
        """Cast camera rays (origin at the camera) through ``pixels`` (ascending flat indices of
        ``rays``, the rays of an image of ``size`` (H, W)) and shade the hits; returns the
        samples of the rays that hit."""
        # np.take for rows: numpy's fancy indexing loops per element, ~4-10x slower on (N, 3)
        rays = np.take(rays, pixels, axis=0)
        result = cast(self.scene, packed_rays(0.0, rays))
        t_hit = result["t_hit"]
        local = np.flatnonzero(np.isfinite(t_hit))
        index = pixels[local]
        depth = t_hit[local]
        geometry = result["geometry_ids"][local].astype(np.int64)
        face = result["primitive_ids"][local].astype(np.int64)
        uv = np.take(result["primitive_uvs"], local, axis=0).astype(np.float64)
        face_normal = np.take(result["primitive_normals"], local, axis=0).astype(np.float64)
        bary = np.stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
        obj_index = self._object_of_geometry[geometry]
        points = depth[:, None].astype(np.float64) * np.take(rays, local, axis=0)

        k = len(index)
        nocs = np.zeros((k, 3))
        normals = np.zeros((k, 3))
        albedo = np.zeros((k, 3))
        specular, shininess, dropout = np.zeros(k), np.ones(k), np.zeros(k)
        handle = np.zeros(k, dtype=bool)
        for i, obj in enumerate(self.objects):
            sel = np.flatnonzero(obj_index == i)
            if not len(sel):
                continue
            shape = obj.shape
            f = face[sel]
            corners = np.take(np.asarray(shape.mesh.faces), f, axis=0)
            weights = np.take(bary, sel, axis=0)
            obj_nocs = np.einsum("nk,nkc->nc", weights, np.take(shape.nocs_vertices, corners, axis=0))
            nocs[sel] = obj_nocs
            # float64 before the einsum: the same products and sums, ~10x faster than einsum's
            # own mixed-type (float32 normals) buffering
            n_obj = np.einsum("nk,nkc->nc", weights, np.take(shape.corner_normals, f, axis=0).astype(np.float64))
            normals[sel] = n_obj @ obj.pose.rotation.T
            parts = shape.face_parts[f]
            albedo[sel], specular[sel], shininess[sel], dropout[sel] = obj.material.evaluate(parts, obj_nocs, n_obj)
            if shape.class_id == MUG:
                handle[sel] = shape.part_faces("handle")[f]
        normals /= np.maximum(np.sqrt(np.einsum("ij,ij->i", normals, normals)), 1e-12)[:, None]
        # the geometric normal facing the camera: shadow-ray offsets, and the fallback where an
        # interpolated normal turns away from the camera at a silhouette
        face_normal *= np.where(np.einsum("ij,ij->i", face_normal, points) > 0, -1.0, 1.0)[:, None]
        away = np.einsum("ij,ij->i", normals, points) >= 0
        normals[away] = face_normal[away]
        # shadow rays leave along the geometric normal, for the lights the shading normal faces
        # (the lights that ``shade`` can use), one per block of a surface (``SHADOW_STEP``)
        facing = facing_lights(points, normals, lighting)

        def same_surface(point: np.ndarray, top_left: np.ndarray) -> np.ndarray:
            return (obj_index[point] == obj_index[top_left]) & (np.abs(depth[point] - depth[top_left]) <= SHADOW_JOIN_DEPTH_M)

        lit = facing & ~_block_blocked(self.scene, points, face_normal, lighting, index, size, facing, SHADOW_STEP, same=same_surface)
        color = shade(points, normals, albedo, specular, shininess, lighting, lit)
        holes = surface_dropout(albedo, specular, normals, points)
        return _Samples(index, depth, obj_index, nocs, normals, color, dropout, holes, handle)


def put_rows(out: np.ndarray, index: np.ndarray, rows: np.ndarray) -> None:
    """``out[index] = rows`` along the first axis of a C-contiguous ``out``, each row moved as one
    item: numpy's fancy assignment of (N, 3) rows loops per element, ~2x slower."""
    if out.ndim == 1 or not len(index):
        out[index] = rows
        return
    item = np.dtype((np.void, out.itemsize * (out.size // len(out))))
    rows = np.ascontiguousarray(rows, dtype=out.dtype).reshape(len(index), -1)
    out.reshape(len(out), -1).view(item)[index, 0] = rows.view(item)[:, 0]


def _object_pixels(vertex_sets: list[np.ndarray], intrinsics: Intrinsics) -> np.ndarray:
    """Ascending flat indices of the pixels that may see an object (all if one is behind the camera).

    Args:
        vertex_sets: per object, its (V, 3) camera-frame vertices.

    A mesh in front of the camera projects inside the convex hull of its projected vertices
    (each triangle inside that of its corners); the hull, grown by a pixel, holds every pixel
    centre that can see the object: a quarter fewer rays than the hull of its bounding box.
    """
    import cv2

    h, w = intrinsics.height, intrinsics.width
    inside = np.zeros((h, w), dtype=np.uint8)
    for vertices in vertex_sets:
        if not len(vertices):
            continue
        if np.any(vertices[:, 2] <= 1e-6):
            return np.arange(h * w)
        uv = project(vertices.astype(np.float64), intrinsics)
        if np.abs(uv).max() < 1e5:  # sub-pixel (1/16) vertices in int32
            hull = cv2.convexHull(np.round(uv * 16.0).astype(np.int32))
            cv2.fillConvexPoly(inside, hull, 1, lineType=cv2.LINE_8, shift=4)
        else:  # just in front of the camera: its bounding rectangle, clipped to the image
            u0, v0 = np.floor(uv.min(axis=0)).astype(int)
            u1, v1 = np.ceil(uv.max(axis=0)).astype(int)
            inside[max(v0, 0) : max(min(v1 + 1, h), 0), max(u0, 0) : max(min(u1 + 1, w), 0)] = 1
    return np.flatnonzero(cv2.dilate(inside, np.ones((3, 3), np.uint8)))


def shadow_receivers(objects: list[SceneObject], lighting: Lighting, background: Background, *, step: int = 4, margin: float = 1.15) -> np.ndarray:
    """(L, H, W) bool: per light, a conservative superset of the background pixels the objects can
    shadow from it.

    Testing shadow rays from every background pixel costs more than the rest of a frame, while
    shadows cover a few percent of it. A point can only be shadowed from a light if it lies in
    the cone behind an object's bounding sphere seen from that light. That test runs on every
    ``step``-th pixel with the sphere grown by ``margin``; the coarse mask is dilated by two
    cells, so the pixels between the samples are covered too (a miss needs a shadow edge that
    cuts a depth discontinuity within ``2 * step`` pixels of the sampled one).
    """
    import cv2

    h, w = background.depth_m.shape
    k = background.intrinsics
    depth = background.depth_m[::step, ::step].astype(np.float64)
    v, u = np.mgrid[0:h:step, 0:w:step]
    samples = np.stack([(u - k.cx) * depth / k.fx, (v - k.cy) * depth / k.fy, depth], axis=-1).reshape(-1, 3)
    has_depth = depth.reshape(-1) > 0
    cones = np.zeros((len(lighting.lights), h, w), dtype=bool)
    for cone, light in zip(cones, lighting.lights):
        to_sample = samples - light.position
        length2 = np.einsum("ij,ij->i", to_sample, to_sample)
        coarse = np.zeros(depth.shape, dtype=bool)
        flat = coarse.reshape(-1)
        for obj in objects:
            radius = margin * obj.pose.scale / 2.0
            offset = obj.pose.translation - light.position
            distance = float(np.linalg.norm(offset))
            if distance <= radius:  # a light inside the object: anything goes
                flat[:] = True
                break
            axis = offset / distance
            along = to_sample @ axis
            tan2 = radius**2 / (distance**2 - radius**2)
            inside = (along > distance - radius) & (length2 - along**2 <= along**2 * tan2)
            flat |= inside & has_depth
        dilated = cv2.dilate(coarse.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        cone[:] = np.repeat(np.repeat(dilated, step, axis=0), step, axis=1)[:h, :w]
    return cones


SHADOW_STEP = 2
"""Shadow rays are traced from one pixel per ``SHADOW_STEP`` x ``SHADOW_STEP`` block of a
surface (its top-left one), whose result the block shares: they cost more than the rest of a
frame (on objects ~180 ns a ray: they start inside the objects' dense hierarchy), this needs
about a third of them, and shadow edges get 2 pixels coarse."""

SHADOW_JOIN_DEPTH_M = 0.005
"""An object pixel shares its block's shadow rays only if the top-left pixel is on the same
object within this depth (not a mug's handle in front of its body); else it traces its own."""


def block_visibility(scene, points: np.ndarray, normals: np.ndarray, lighting: Lighting, mask: np.ndarray, *, step: int = SHADOW_STEP) -> np.ndarray:
    """``visibility`` of the pixels of ``mask`` (H, W), shadow rays traced on one pixel per ``step`` block.

    Args:
        scene: the occluders (an open3d ``RaycastingScene``).
        points: (N, 3) camera-frame points of the mask's pixels, in row-major order.
        normals: (N, 3) their outward normals.
        lighting: the lights.
        mask: (H, W) bool, the pixels that ``points`` belong to.

    Returns:
        (L, N) bool. Whether a pixel faces a light is its own; whether an occluder hides the
        light is that of its block's top-left pixel when that one is in the mask, else its own
        (at an object's foot, a silhouette), so contact shadows stay whole.
    """
    facing = facing_lights(points, normals, lighting)
    return facing & ~_block_blocked(scene, points, normals, lighting, np.flatnonzero(mask), mask.shape, facing, step)


def _block_blocked(
    scene, points: np.ndarray, normals: np.ndarray, lighting: Lighting, flat: np.ndarray, size: tuple[int, int],
    facing: np.ndarray, step: int, *, same: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """``blocked_lights`` of ``points`` at the pixels ``flat`` (ascending flat indices in an image of
    ``size``), traced on one pixel per ``step`` block (see ``block_visibility``).

    A point takes the result of its block's top-left pixel for the lights both face when that
    pixel is among the points and ``same(points, top_left_points)`` (index arrays into
    ``points``) holds for the pair (default: always); it traces the other lights it faces (at a
    crease, a terminator) and, without such a top-left pixel, all of them itself.
    """
    h, w = size
    if step == 1 or len(flat) == 0:
        return blocked_lights(scene, points, normals, lighting, facing)
    rows, cols = np.divmod(flat, w)
    block_row, block_col = rows // step, cols // step
    blocks_wide = -(-w // step)
    block = block_row * blocks_wide + block_col  # per point
    is_top_left = (rows == block_row * step) & (cols == block_col * step)
    top_left = np.full(-(-h // step) * blocks_wide, -1, dtype=np.int64)
    top_left[block[is_top_left]] = np.flatnonzero(is_top_left)
    source = np.take(top_left, block)  # the point whose rays this one shares, -1: none
    alone = source < 0
    if same is not None:
        joins = np.flatnonzero(~alone)
        alone[joins] = ~same(joins, source[joins])
    source[alone] = np.flatnonzero(alone)  # traces for itself
    own = source == np.arange(len(source))  # top-left pixels and the points alone
    # (L, N) gathers along N with np.take: fancy indexing loops per element, ~5x slower
    trace = facing & (own[None, :] | ~np.take(facing, source, axis=1))
    found = blocked_lights(scene, points, normals, lighting, trace)  # False where not traced
    return facing & (found | np.take(found, source, axis=1))


def _background_shadows(background: Background, lighting: Lighting, scene: _ObjectScene, covered: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The background pixels that the objects shadow, and how much of their light they keep.

    Returns:
        (S,) ascending flat pixel indices and (S, 3) factors for their linear colour.
    """
    intrinsics = background.intrinsics
    h, w = intrinsics.height, intrinsics.width
    none = np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    if not scene.objects:
        return none
    depth = background.depth_m.reshape(-1)
    cones = shadow_receivers(scene.objects, lighting, background).reshape(len(lighting.lights), -1)
    receivers = (depth > 0) & ~covered & cones.any(axis=0)
    receive = np.flatnonzero(receivers)
    if not len(receive):
        return none
    rows, cols = np.divmod(receive, w)  # lift only the receivers
    z = depth[receive].astype(np.float64)
    points = np.stack([(cols - intrinsics.cx) * z / intrinsics.fx, (rows - intrinsics.cy) * z / intrinsics.fy, z], axis=1)
    normals = np.take(background.surface_normals().reshape(-1, 3), receive, axis=0).astype(np.float64)
    facing = facing_lights(points, normals, lighting)
    # rays only for the lights whose cones hold the pixel
    blocked = _block_blocked(scene.scene, points, normals, lighting, receive, (h, w), facing & np.take(cones, receive, axis=1), SHADOW_STEP)
    shadowed = np.flatnonzero(blocked.any(axis=0))
    if not len(shadowed):
        return none
    lit = facing[:, shadowed] & ~blocked[:, shadowed]
    return receive[shadowed], shadow_ratio(np.take(points, shadowed, axis=0), np.take(normals, shadowed, axis=0), lighting, lit)


def _background_linear_at(background: Background | None, pixels: np.ndarray, shadows: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(P, 3) linear colour of the background at ``pixels`` (ascending flat indices), shadows applied."""
    if background is None:
        return np.zeros((len(pixels), 3))
    linear = linear_from_srgb(background.rgb.reshape(-1, 3)[pixels]).astype(np.float64)
    index, ratio = shadows
    if len(index) and len(pixels):
        at = np.minimum(np.searchsorted(pixels, index), len(pixels) - 1)
        inside = pixels[at] == index
        linear[at[inside]] *= ratio[inside]
    return linear


def render(
    objects: list[SceneObject],
    intrinsics: Intrinsics,
    *,
    lighting: Lighting | None = None,
    background: Background | None = None,
    supersample: int = 1,
    depth_test: bool = True,
) -> Rendering:
    """Render posed objects, composited over ``background`` by a per-pixel depth test.

    Args:
        objects: the posed shapes (instance ids must be unique and in 1..254).
        intrinsics: the camera (the background's, when there is one).
        lighting: lights in the camera frame; defaults to the background's.
        background: the RGB-D image behind the objects (None: black, no depth). Objects shadow it.
        supersample: k > 1 averages k x k stratified rays per pixel for the colour (antialiasing).
        depth_test: False pastes the objects over the background wherever they are (the
            non-context baseline): no occlusion by the background and no shadows on it.

    Returns:
        The rendering: colour and composed depth plus exact object labels.
    """
    if lighting is None:
        if background is None:
            raise ValueError("render needs lighting or a background that carries it")
        lighting = background.lighting
    ids = [obj.instance_id for obj in objects]
    if len(set(ids)) != len(ids) or any(not 1 <= i <= 254 for i in ids):
        raise ValueError(f"instance ids must be unique and in 1..254, got {ids}")
    if supersample < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    h, w = intrinsics.height, intrinsics.width
    if background is not None and background.depth_m.shape != (h, w):
        raise ValueError(f"background is {background.depth_m.shape}, intrinsics say {(h, w)}")

    n = h * w
    scene = _ObjectScene(objects)
    pixels = _object_pixels(scene.vertices, intrinsics)
    centre = scene.trace(pixel_rays(intrinsics), lighting, pixels, (h, w))
    bg_depth = background.depth_m.reshape(-1) if background is not None else np.zeros(n, np.float32)

    def in_front(samples: _Samples) -> np.ndarray:
        if not depth_test:
            return np.ones(len(samples.index), dtype=bool)
        behind = bg_depth[samples.index]
        return (behind <= 0) | (samples.depth < behind)

    visible = in_front(centre)
    shown = centre.index[visible]  # flat pixels where an object shows
    covered = np.zeros(n, dtype=bool)
    covered[shown] = True
    shadows = (np.zeros(0, dtype=np.int64), np.zeros((0, 3)))
    if depth_test and background is not None:
        shadows = _background_shadows(background, lighting, scene, covered)

    # only the pixels that the objects or their shadows change go to linear RGB and back (the
    # rest is the background's colour as it is: sRGB -> linear -> sRGB returns every 8-bit code)
    rgb = background.rgb.reshape(-1, 3).copy() if background is not None else np.zeros((n, 3), dtype=np.uint8)
    if len(shadows[0]):
        put_rows(rgb, shadows[0], srgb_from_linear(_background_linear_at(background, shadows[0], shadows)))
    if supersample == 1:
        put_rows(rgb, shown, srgb_from_linear(np.compress(visible, centre.color, axis=0)))
    else:
        behind = _background_linear_at(background, pixels, shadows)
        linear = np.zeros((len(pixels), 3))
        steps = (np.arange(supersample) + 0.5) / supersample - 0.5
        for dy in steps:
            for dx in steps:
                sub = scene.trace(pixel_rays(intrinsics, (dx, dy)), lighting, pixels, (h, w))
                front = in_front(sub)
                sample = behind.copy()
                sample[np.searchsorted(pixels, sub.index[front])] = sub.color[front]
                linear += sample
        put_rows(rgb, pixels, srgb_from_linear(linear / supersample**2))

    def labels(values: np.ndarray, dtype) -> np.ndarray:
        out = np.zeros((n,) + values.shape[1:], dtype=dtype)
        put_rows(out, shown, np.compress(visible, values, axis=0))  # ~5x faster than a mask index on rows
        return out

    id_table = np.array([obj.instance_id for obj in objects], dtype=np.int32)
    instance_ids = labels(id_table[centre.object_index] if len(objects) else centre.object_index, np.int32)
    composed = bg_depth.astype(np.float32)  # a copy
    composed[shown] = centre.depth[visible]
    counts = np.bincount(instance_ids[shown], minlength=256)
    handle_counts = np.bincount(instance_ids[shown[centre.handle[visible]]], minlength=256)
    return Rendering(
        rgb=rgb.reshape(h, w, 3),
        depth_m=composed.reshape(h, w),
        object_depth_m=labels(centre.depth, np.float32).reshape(h, w),
        instance_ids=instance_ids.reshape(h, w),
        nocs=labels(centre.nocs, np.float32).reshape(h, w, 3),
        normals=labels(centre.normals, np.float32).reshape(h, w, 3),
        depth_dropout=labels(centre.dropout, np.float32).reshape(h, w),
        surface_holes=labels(centre.holes, np.float32).reshape(h, w),
        handle_pixels={obj.instance_id: int(handle_counts[obj.instance_id]) for obj in objects if obj.shape.class_id == MUG},
        pixel_counts={obj.instance_id: int(counts[obj.instance_id]) for obj in objects},
    )
