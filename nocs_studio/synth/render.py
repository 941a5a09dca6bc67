"""Raycast rendering of posed shapes into an RGB-D background (open3d ``RaycastingScene``, CPU).

One ray per pixel centre gives exact labels: z-depth, instance ids, and NOCS coordinates
interpolated with the hit's barycentric coordinates from the per-vertex NOCS values. Colour is
shaded (``shading``) with shadow rays, composited with the background by a depth test, and
optionally supersampled with extra rays per pixel (labels stay those of the pixel centre).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..categories import MUG
from ..geometry import Intrinsics, ObjectPose, project, transform_points
from .background import Background
from .materials import Material
from .shading import Lighting, linear_from_srgb, shade, shadow_ratio, srgb_from_linear, visibility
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
        depth_dropout: (H, W) float32 the surfaces' chance of missing depth in a real sensor.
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
    """Surface samples of one ray per pixel (flat arrays over all pixels)."""

    hit: np.ndarray
    depth: np.ndarray
    object_index: np.ndarray
    nocs: np.ndarray
    normals: np.ndarray
    color: np.ndarray
    dropout: np.ndarray
    handle: np.ndarray


class _ObjectScene:
    """The objects of a frame in an open3d raycasting scene, with their per-face attributes."""

    def __init__(self, objects: list[SceneObject]):
        import open3d as o3d

        self.objects = objects
        self.scene = o3d.t.geometry.RaycastingScene()
        self.geometry_to_object: dict[int, int] = {}
        for index, obj in enumerate(objects):
            vertices = transform_points(obj.pose.rt, obj.shape.mesh.vertices).astype(np.float32)
            faces = np.asarray(obj.shape.mesh.faces, dtype=np.uint32)
            gid = self.scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(faces))
            self.geometry_to_object[int(gid)] = index

    def trace(self, rays: np.ndarray, lighting: Lighting, pixels: np.ndarray) -> _Samples:
        """Cast camera rays (origin at the camera) through ``pixels`` (flat indices) and shade the hits.

        Returns samples over all ``len(rays)`` pixels; those outside ``pixels`` are misses.
        """
        import open3d as o3d

        n = len(rays)
        rays = rays[pixels]
        packed = np.concatenate([np.zeros_like(rays), rays], axis=1).astype(np.float32)
        result = self.scene.cast_rays(o3d.core.Tensor(packed))
        t_hit = result["t_hit"].numpy()
        local = np.nonzero(np.isfinite(t_hit))[0]
        index = pixels[local]
        hit = np.zeros(n, dtype=bool)
        hit[index] = True
        depth = np.zeros(n, dtype=np.float32)
        depth[index] = t_hit[local]
        geometry = result["geometry_ids"].numpy()[local].astype(np.int64)
        face = result["primitive_ids"].numpy()[local].astype(np.int64)
        uv = result["primitive_uvs"].numpy()[local].astype(np.float64)
        face_normal = result["primitive_normals"].numpy()[local].astype(np.float64)
        bary = np.stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
        table = np.full(max(self.geometry_to_object, default=-1) + 1, -1, dtype=np.int64)
        table[list(self.geometry_to_object)] = list(self.geometry_to_object.values())
        obj_index = table[geometry] if len(local) else np.zeros(0, np.int64)
        points = t_hit[local, None].astype(np.float64) * rays[local]

        k = len(index)
        nocs = np.zeros((k, 3))
        normals = np.zeros((k, 3))
        albedo = np.zeros((k, 3))
        specular, shininess, dropout = np.zeros(k), np.ones(k), np.zeros(k)
        handle = np.zeros(k, dtype=bool)
        for i, obj in enumerate(self.objects):
            sel = obj_index == i
            if not sel.any():
                continue
            shape = obj.shape
            f = face[sel]
            corners = shape.mesh.faces[f]
            nocs[sel] = np.einsum("nk,nkc->nc", bary[sel], shape.nocs_vertices[corners])
            n_obj = np.einsum("nk,nkc->nc", bary[sel], shape.corner_normals[f])
            normals[sel] = n_obj @ obj.pose.rotation.T
            parts = shape.face_parts[f]
            albedo[sel], specular[sel], shininess[sel], dropout[sel] = obj.material.evaluate(parts, nocs[sel])
            if shape.class_id == MUG:
                handle[sel] = shape.part_faces("handle")[f]
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
        # the geometric normal facing the camera: shadow-ray offsets, and the fallback where an
        # interpolated normal turns away from the camera at a silhouette
        face_normal *= np.where(np.einsum("ij,ij->i", face_normal, points) > 0, -1.0, 1.0)[:, None]
        away = np.einsum("ij,ij->i", normals, points) >= 0
        normals[away] = face_normal[away]
        lit = visibility(self.scene, points, face_normal, lighting)
        color = shade(points, normals, albedo, specular, shininess, lighting, lit)

        def full(values: np.ndarray, fill: float = 0.0) -> np.ndarray:
            out = np.full((n,) + values.shape[1:], fill, dtype=values.dtype)
            out[index] = values
            return out

        return _Samples(
            hit=hit,
            depth=depth,
            object_index=full(obj_index, -1),
            nocs=full(nocs),
            normals=full(normals),
            color=full(color),
            dropout=full(dropout),
            handle=full(handle, False),
        )


def _object_pixels(objects: list[SceneObject], intrinsics: Intrinsics) -> np.ndarray:
    """Flat indices of the pixels inside the objects' projected bounding boxes (all if one is behind)."""
    h, w = intrinsics.height, intrinsics.width
    inside = np.zeros((h, w), dtype=bool)
    for obj in objects:
        corners = obj.pose.corners()
        if np.any(corners[:, 2] <= 1e-6):
            return np.arange(h * w)
        uv = project(corners, intrinsics)
        u0, v0 = np.floor(uv.min(axis=0)).astype(int) - 1
        u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 1
        inside[max(v0, 0) : max(min(v1 + 1, h), 0), max(u0, 0) : max(min(u1 + 1, w), 0)] = True
    return np.flatnonzero(inside)


def shadow_receivers(objects: list[SceneObject], lighting: Lighting, background: Background, *, step: int = 4, margin: float = 1.15) -> np.ndarray:
    """(H, W) bool: a conservative superset of the background pixels the objects can shadow.

    Testing shadow rays from every background pixel costs more than the rest of a frame, while
    shadows cover a few percent of it. A point can only be shadowed if it lies in the cone
    behind an object's bounding sphere seen from a light. That test runs on every ``step``-th
    pixel with the sphere grown by ``margin``; the coarse mask is dilated by two cells, so the
    pixels between the samples are covered too (a miss needs a shadow edge that cuts a depth
    discontinuity within ``2 * step`` pixels of the sampled one).
    """
    import cv2

    h, w = background.depth_m.shape
    k = background.intrinsics
    depth = background.depth_m[::step, ::step].astype(np.float64)
    v, u = np.mgrid[0:h:step, 0:w:step]
    samples = np.stack([(u - k.cx) * depth / k.fx, (v - k.cy) * depth / k.fy, depth], axis=-1).reshape(-1, 3)
    coarse = np.zeros(depth.shape, dtype=bool)
    has_depth = depth.reshape(-1) > 0
    flat = coarse.reshape(-1)
    for light in lighting.lights:
        to_sample = samples - light.position
        length2 = np.einsum("ij,ij->i", to_sample, to_sample)
        for obj in objects:
            radius = margin * obj.pose.scale / 2.0
            offset = obj.pose.translation - light.position
            distance = float(np.linalg.norm(offset))
            if distance <= radius:
                return np.ones((h, w), dtype=bool)  # a light inside the object: anything goes
            axis = offset / distance
            along = to_sample @ axis
            tan2 = radius**2 / (distance**2 - radius**2)
            inside = (along > distance - radius) & (length2 - along**2 <= along**2 * tan2)
            flat |= inside & has_depth
    dilated = cv2.dilate(coarse.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    return np.repeat(np.repeat(dilated, step, axis=0), step, axis=1)[:h, :w]


SHADOW_STEP = 2
"""Shadow rays of background surfaces are traced from one pixel per ``SHADOW_STEP`` x
``SHADOW_STEP`` block (its top-left one), whose result the whole block shares: they cost as
much as the rest of a frame, this needs a quarter of them, and shadow edges get 2 pixels
coarse. Object pixels always get their own rays."""


def block_visibility(scene, points: np.ndarray, normals: np.ndarray, lighting: Lighting, mask: np.ndarray, *, step: int = SHADOW_STEP) -> np.ndarray:
    """``visibility`` of the pixels of ``mask`` (H, W), traced on one pixel per ``step`` block.

    Args:
        scene: the occluders (an open3d ``RaycastingScene``).
        points: (N, 3) camera-frame points of the mask's pixels, in row-major order.
        normals: (N, 3) their outward normals.
        lighting: the lights.
        mask: (H, W) bool, the pixels that ``points`` belong to.

    Returns:
        (L, N) bool. A block whose top-left pixel is in the mask shares that pixel's result;
        the pixels of other blocks (at an object's foot, a silhouette) are traced themselves,
        so contact shadows stay whole.
    """
    h, w = mask.shape
    flat = np.flatnonzero(mask)
    if step == 1 or len(flat) == 0:
        return visibility(scene, points, normals, lighting)
    sampled = np.repeat(np.repeat(mask[::step, ::step], step, axis=0), step, axis=1)[:h, :w]
    top_left = np.zeros((h, w), dtype=bool)
    top_left[::step, ::step] = True
    traced = ((mask & top_left) | (mask & ~sampled)).reshape(-1)[flat]  # per point of the mask
    lit_traced = visibility(scene, points[traced], normals[traced], lighting)
    grid = np.ones((len(lighting.lights), h, w), dtype=bool)
    grid.reshape(len(lighting.lights), -1)[:, flat[traced]] = lit_traced
    blocks = np.repeat(np.repeat(grid[:, ::step, ::step], step, axis=1), step, axis=2)[:, :h, :w]
    grid = np.where(sampled[None], blocks, grid)
    return grid.reshape(len(lighting.lights), -1)[:, flat]


def _background_linear(background: Background | None, intrinsics: Intrinsics, lighting: Lighting, scene: _ObjectScene, covered: np.ndarray) -> np.ndarray:
    """(H * W, 3) linear background colour, darkened where the objects shadow it."""
    n = intrinsics.width * intrinsics.height
    if background is None:
        return np.zeros((n, 3))
    linear = linear_from_srgb(background.rgb).reshape(-1, 3).astype(np.float64)
    if not scene.objects:
        return linear
    h, w = intrinsics.height, intrinsics.width
    depth = background.depth_m.reshape(-1)
    receivers = (depth > 0) & ~covered & shadow_receivers(scene.objects, lighting, background).reshape(-1)
    receive = np.flatnonzero(receivers)
    if len(receive):
        rows, cols = np.divmod(receive, w)  # lift only the receivers
        z = depth[receive].astype(np.float64)
        points = np.stack([(cols - intrinsics.cx) * z / intrinsics.fx, (rows - intrinsics.cy) * z / intrinsics.fy, z], axis=1)
        normals = background.surface_normals().reshape(-1, 3)[receive].astype(np.float64)
        lit = block_visibility(scene.scene, points, normals, lighting, receivers.reshape(h, w))
        shadowed = ~lit.all(axis=0)
        if shadowed.any():
            ratio = shadow_ratio(points[shadowed], normals[shadowed], lighting, lit[:, shadowed])
            linear[receive[shadowed]] *= ratio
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

    scene = _ObjectScene(objects)
    pixels = _object_pixels(objects, intrinsics)
    centre = scene.trace(pixel_rays(intrinsics), lighting, pixels)
    bg_depth = background.depth_m.reshape(-1) if background is not None else np.zeros(h * w, np.float32)
    if depth_test:
        in_front = lambda s: s.hit & ((bg_depth <= 0) | (s.depth < bg_depth))  # noqa: E731
    else:
        in_front = lambda s: s.hit  # noqa: E731
    visible = in_front(centre)
    bg_linear = _background_linear(background, intrinsics, lighting, scene if depth_test else _ObjectScene([]), visible)

    if supersample == 1:
        linear = np.where(visible[:, None], centre.color, bg_linear)
    else:
        linear = np.zeros((h * w, 3))
        steps = (np.arange(supersample) + 0.5) / supersample - 0.5
        for dy in steps:
            for dx in steps:
                sub = scene.trace(pixel_rays(intrinsics, (dx, dy)), lighting, pixels)
                linear += np.where(in_front(sub)[:, None], sub.color, bg_linear)
        linear /= supersample**2

    object_index = np.where(visible, centre.object_index, -1)
    id_table = np.array([obj.instance_id for obj in objects] + [0], dtype=np.int32)
    instance_ids = id_table[object_index]  # -1 picks the trailing 0
    object_depth = np.where(visible, centre.depth, 0.0).astype(np.float32)
    composed = np.where(visible, centre.depth, bg_depth).astype(np.float32)
    counts = np.bincount(instance_ids, minlength=256)
    handle_counts = np.bincount(instance_ids[centre.handle & visible], minlength=256)
    return Rendering(
        rgb=srgb_from_linear(linear).reshape(h, w, 3),
        depth_m=composed.reshape(h, w),
        object_depth_m=object_depth.reshape(h, w),
        instance_ids=instance_ids.reshape(h, w),
        nocs=np.where(visible[:, None], centre.nocs, 0.0).astype(np.float32).reshape(h, w, 3),
        normals=np.where(visible[:, None], centre.normals, 0.0).astype(np.float32).reshape(h, w, 3),
        depth_dropout=np.where(visible, centre.dropout, 0.0).astype(np.float32).reshape(h, w),
        handle_pixels={obj.instance_id: int(handle_counts[obj.instance_id]) for obj in objects if obj.shape.class_id == MUG},
        pixel_counts={obj.instance_id: int(counts[obj.instance_id]) for obj in objects},
    )
