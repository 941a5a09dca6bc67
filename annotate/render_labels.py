"""Per-frame instance masks, NOCS maps and handle visibility, raycast from the labelled objects.

The labels are rendered the way the CAMERA engine renders its ground truth
(``nocs_studio.synth.render``): one open3d ray per pixel centre (``synth.render.pixel_rays``),
instance ids from the hit's geometry id, NOCS interpolated from the per-vertex NOCS with the hit's
barycentric coordinates, the mug handle's visibility by the engine's pixel rule
(``HANDLE_MIN_PIXELS`` / ``HANDLE_MIN_FRACTION``). What differs is the cost model: the engine
builds a scene in each frame's camera frame and shades colour, 80-120 ms a frame for five
objects at 640x480 (measured, ``nocs-studio bench annotate``: its baseline); a sequence's objects stand still in
the world, so here one scene holds them all in the world frame and each frame only casts its rays
(from the camera centre, through the pixels inside the objects' projected boxes), and no colour.
``tests/test_annotate_render_labels.py`` checks that both give the same labels.

Occlusion by things that are not labelled (a hand, a distractor, another object's unmodelled part)
comes from the frame's measured depth: a pixel whose measured depth is clearly in front of the
rendered surface (by ``occlusion_margin_m`` plus ``occlusion_margin_ratio`` of the depth, above the
sensor's noise) shows the occluder, not the object.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from nocs_studio.categories import MUG
from nocs_studio.geometry import Intrinsics, ObjectPose, box_corners, project, transform_points

from .object_model import ObjectModel


@dataclass(frozen=True)
class LabelObject:
    """A labelled object to render.

    Attributes:
        instance_id: its id in the masks (1..254).
        class_id: NOCS class id.
        model: its mesh (scan or template).
        world_pose: 4x4 rigid object-to-world transform (the model's box centre and axes).
        name: the meta file's model name.
    """

    instance_id: int
    class_id: int
    model: ObjectModel
    world_pose: np.ndarray
    name: str = ""

    def pose_in(self, camera_to_world: np.ndarray, *, handle_visible: bool = True) -> ObjectPose:
        """Its NOCS pose in a camera at ``camera_to_world`` (scale: the model's box diagonal)."""
        object_to_camera = np.linalg.inv(camera_to_world) @ self.world_pose
        shape = self.model.shape
        return ObjectPose(self.class_id, object_to_camera[:3, :3], object_to_camera[:3, 3], shape.scale_m,
                          shape.extents, handle_visible)


@dataclass(frozen=True)
class RenderedLabels:
    """The labels of one frame.

    Attributes:
        instance_ids: (H, W) int32 visible instance per pixel, 0 elsewhere.
        nocs: (H, W, 3) float32 NOCS of the visible pixels, 0 elsewhere.
        depth_m: (H, W) float32 rendered depth of the visible pixels, 0 elsewhere.
        poses: per object (the renderer's order), its camera-frame pose (with handle visibility).
        pixel_counts: per object, visible pixels.
        occluded_counts: per object, pixels hidden by the measured depth.
    """

    instance_ids: np.ndarray
    nocs: np.ndarray
    depth_m: np.ndarray
    poses: tuple[ObjectPose, ...]
    pixel_counts: tuple[int, ...]
    occluded_counts: tuple[int, ...]


class LabelRenderer:
    """Renders the labels of still objects into any frame of a sequence.

    Args:
        objects: the objects (instance ids unique, 1..254).
        intrinsics: the frames' camera.
        occlusion_margin_m / occlusion_margin_ratio: measured depth this far (plus this share of the
            depth) in front of the rendered surface occludes it.
    """

    def __init__(self, objects: list[LabelObject], intrinsics: Intrinsics, *, occlusion_margin_m: float = 0.01,
                 occlusion_margin_ratio: float = 0.02):
        import open3d as o3d

        ids = [o.instance_id for o in objects]
        if len(set(ids)) != len(ids) or any(not 1 <= i <= 254 for i in ids):
            raise ValueError(f"instance ids must be unique and in 1..254, got {ids}")
        self.objects = list(objects)
        self.intrinsics = intrinsics
        self.occlusion_margin_m = occlusion_margin_m
        self.occlusion_margin_ratio = occlusion_margin_ratio
        self._scene = o3d.t.geometry.RaycastingScene()
        face_nocs, handle, geometry_ids = [], [], []
        for obj in self.objects:
            shape = obj.model.shape
            vertices = transform_points(obj.world_pose, obj.model.metric_vertices()).astype(np.float32)
            faces = np.asarray(shape.mesh.faces, dtype=np.uint32)
            geometry_ids.append(int(self._scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(faces))))
            face_nocs.append(np.asarray(shape.nocs_vertices, dtype=np.float32)[faces.astype(np.int64)])
            handle.append(shape.part_faces("handle") if obj.class_id == MUG else np.zeros(len(faces), dtype=bool))
        # all objects' faces in one table (object i's faces start at _face_offset[i]): one gather per frame
        self._face_offset = np.concatenate([[0], np.cumsum([len(f) for f in face_nocs])[:-1]]).astype(np.int64)
        self._face_nocs = np.concatenate(face_nocs) if face_nocs else np.zeros((0, 3, 3), np.float32)
        self._face_handle = np.concatenate(handle) if handle else np.zeros(0, bool)
        self._object_of_geometry = np.full(max(geometry_ids, default=-1) + 2, -1, dtype=np.int64)
        self._object_of_geometry[geometry_ids] = np.arange(len(geometry_ids))
        self._corners = [transform_points(o.world_pose, box_corners(o.model.size_m)) for o in self.objects]

    def _pixels(self, world_to_camera: np.ndarray) -> np.ndarray:
        """Flat indices of the pixels inside the objects' projected boxes (all when one crosses the camera plane).

        A box's silhouette is the convex hull of its projected corners: filling that polygon casts
        about half the rays of its axis-aligned bounding rectangle.
        """
        import cv2

        k = self.intrinsics
        inside = np.zeros((k.height, k.width), dtype=np.uint8)
        for corners in self._corners:
            camera = transform_points(world_to_camera, corners)
            if np.all(camera[:, 2] <= 0):
                continue
            if np.any(camera[:, 2] <= 1e-6):
                return np.arange(k.height * k.width)
            uv = project(camera, k)
            if np.abs(uv).max() > 1e6:
                return np.arange(k.height * k.width)
            hull = cv2.convexHull(np.round(uv).astype(np.int32))
            cv2.fillConvexPoly(inside, hull, 1)
            cv2.polylines(inside, [hull], True, 1, thickness=3)  # a pixel's margin round the rounded polygon
        return np.flatnonzero(inside)

    @staticmethod
    @lru_cache(maxsize=4)
    def _rays(intrinsics: Intrinsics) -> np.ndarray:
        from nocs_studio.synth.render import pixel_rays

        return pixel_rays(intrinsics).astype(np.float32)

    def render(self, camera_to_world: np.ndarray, *, measured_depth_m: np.ndarray | None = None) -> RenderedLabels:
        """The labels of the frame seen from ``camera_to_world``, occluded by its measured depth if given."""
        import open3d as o3d

        from nocs_studio.synth.render import HANDLE_MIN_FRACTION, HANDLE_MIN_PIXELS

        k = self.intrinsics
        n = k.width * k.height
        camera_to_world = np.asarray(camera_to_world, dtype=np.float64)
        pixels = self._pixels(np.linalg.inv(camera_to_world))
        rays = np.empty((len(pixels), 6), dtype=np.float32)
        rays[:, :3] = camera_to_world[:3, 3]
        # camera z = 1: t_hit is the z-depth
        rays[:, 3:] = self._rays(k)[pixels] @ camera_to_world[:3, :3].T.astype(np.float32)
        hit = self._scene.cast_rays(o3d.core.Tensor(rays))
        t_hit = hit["t_hit"].numpy()
        local = np.flatnonzero(np.isfinite(t_hit))
        depth = t_hit[local]
        obj_index = self._object_of_geometry[hit["geometry_ids"].numpy()[local].astype(np.int64)]
        face = hit["primitive_ids"].numpy()[local].astype(np.int64)
        uv = hit["primitive_uvs"].numpy()[local]
        flat = pixels[local]
        occluded = np.zeros(len(local), dtype=bool)
        if measured_depth_m is not None:
            measured = np.asarray(measured_depth_m, dtype=np.float32).reshape(-1)[flat]
            margin = self.occlusion_margin_m + self.occlusion_margin_ratio * depth
            occluded = (measured > 0) & np.isfinite(measured) & (measured < depth - margin)

        u, v = uv[:, 0:1], uv[:, 1:2]
        faces = self._face_offset[obj_index] + face
        corners = self._face_nocs[faces]
        nocs = (1.0 - u - v) * corners[:, 0] + u * corners[:, 1] + v * corners[:, 2]
        handle_pixels = np.bincount(obj_index[self._face_handle[faces] & ~occluded], minlength=len(self.objects))
        shown = ~occluded
        id_table = np.array([o.instance_id for o in self.objects], dtype=np.int32)
        instance_ids = np.zeros(n, dtype=np.int32)
        instance_ids[flat[shown]] = id_table[obj_index[shown]]
        nocs_map = np.zeros((n, 3), dtype=np.float32)
        nocs_map[flat[shown]] = nocs[shown]
        depth_map = np.zeros(n, dtype=np.float32)
        depth_map[flat[shown]] = depth[shown]
        counts = np.bincount(obj_index[shown], minlength=len(self.objects))
        hidden = np.bincount(obj_index[occluded], minlength=len(self.objects))
        poses = tuple(
            obj.pose_in(camera_to_world, handle_visible=obj.class_id != MUG or bool(
                handle_pixels[i] >= HANDLE_MIN_PIXELS and handle_pixels[i] >= HANDLE_MIN_FRACTION * counts[i]))
            for i, obj in enumerate(self.objects)
        )
        return RenderedLabels(instance_ids.reshape(k.height, k.width), nocs_map.reshape(k.height, k.width, 3),
                              depth_map.reshape(k.height, k.width), poses, tuple(int(c) for c in counts),
                              tuple(int(c) for c in hidden))
