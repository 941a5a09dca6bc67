"""The 3D scene: coloured cloud, detection and GT boxes with axes and labels, frustum, trajectory.

Handles are made once and updated in place on frame changes (viser sends only the changed
props); box handles live in a pool that grows to the largest count seen and hides the unused.
Node names (stable, for tests): ``/scene/camera/points``, ``/scene/camera/det_<k>`` (box of
the k-th shown detection) with ``/scene/camera/det_<k>_label``, its predicted NOCS shape
``/scene/camera/det_<k>_shape`` and its fit inliers / outliers ``/scene/camera/det_<k>_fit``,
``/scene/camera/gt_<j>``,
``/scene/camera/frustum``, ``/scene/trajectory``, ``/scene/world``.
"""

from __future__ import annotations

import math

import numpy as np
import viser
import viser.transforms as vtf

from nocs_studio.categories import CLASS_COLORS
from nocs_studio.geometry import BOX_EDGES, ObjectPose, posed_box_corners, transform_points
from nocs_studio.label_layout import label_text, place_labels
from nocs_studio.overlays import AXIS_COLORS

from .display import DisplayOptions, shown_detections, shown_ground_truth
from .frame_cache import PreparedFrame

GT_COLOR = (25, 25, 25)
"""GT boxes in 3D: thin near-black lines, unlike any class colour, visible on the white background."""
SELECTED_COLOR = (255, 230, 0)
_CAMERA_TO_Z_UP = vtf.SO3.from_x_radians(-math.pi / 2).wxyz
"""OpenCV camera axes (y down, z forward) shown with z up and the view along +y."""
VIEW_FOV_RAD = math.radians(60.0)
"""Vertical field of view of the 3D view at start."""
LABEL_FONT_SCALE = 0.8
"""viser's ``font_screen_scale`` of the box labels: 12 * 0.8 CSS px text whatever the distance."""
_LABEL_EM_PX = 12.0 * LABEL_FONT_SCALE
_VIEW_HEIGHT_PX = 800.0
"""The 3D view's height the label layout assumes (a 1280x800 window); taller views only add room."""
_LABEL_MARGIN = 1.4
"""Labels are laid out this much larger than estimated: the start view sits behind the frame's
camera, where the same offsets look smaller, and fonts differ in width."""


def line_color(rgb) -> np.ndarray:
    """The uint8 colour to give viser's lines so that they show as the sRGB colour ``rgb``.

    viser's line material treats colours as linear and encodes them to sRGB on screen (points
    it shows as given), so a class colour sent as-is would show washed out; decode it first.
    """
    c = np.asarray(rgb, dtype=np.float64) / 255.0
    linear = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return np.round(linear * 255.0).astype(np.uint8)


def label_sizes_norm(texts: list[str]) -> np.ndarray:
    """(N, 2) estimated widths and heights of viser box labels, in normalised image units (tan of the
    angle) of the start view: about 0.6 em a character plus viser's background padding."""
    focal_px = (_VIEW_HEIGHT_PX / 2.0) / math.tan(VIEW_FOV_RAD / 2.0)
    sizes = [((0.6 * len(t) + 0.6) * _LABEL_EM_PX, 1.6 * _LABEL_EM_PX) for t in texts]
    return _LABEL_MARGIN * np.array(sizes, dtype=np.float64).reshape(-1, 2) / focal_px


def scene_label_positions(boxes: list[tuple[np.ndarray, np.ndarray]], texts: list[str]) -> list[np.ndarray | None]:
    """Camera-frame positions for box labels (bottom-left anchored) that do not overlap as seen
    from the frame's camera, or None for a label left out.

    Each label belongs above the top-left of its box as the camera sees it, at the depth of the
    box's centre; the layout runs in normalised image coordinates (x / z, y / z), where viser's
    constant-size labels have a size independent of depth. Give the boxes best first.

    Args:
        boxes: per label, its box's ``(rt, extents)``.
        texts: the labels' texts.
    """
    anchors, depths, keep = [], [], []
    for rt, extents in boxes:
        corners = posed_box_corners(rt, extents)
        depth = float(rt[2, 3])
        if np.any(corners[:, 2] <= 1e-6) or depth <= 1e-6:
            keep.append(False)  # partly behind the camera: no image position to start from
            continue
        normalised = corners[:, :2] / corners[:, 2:3]
        anchors.append(normalised.min(axis=0))
        depths.append(depth)
        keep.append(True)
    kept_texts = [t for t, k in zip(texts, keep) if k]
    rects = iter(place_labels(np.array(anchors).reshape(-1, 2), label_sizes_norm(kept_texts)))
    depth_of = iter(depths)
    positions: list[np.ndarray | None] = []
    for k in keep:
        if not k:
            positions.append(None)
            continue
        rect, depth = next(rects), next(depth_of)
        positions.append(None if rect is None else np.array([rect[0] * depth, rect[3] * depth, depth]))
    return positions


def box_segments(rt: np.ndarray, extents: np.ndarray, color, *, axes: bool) -> tuple[np.ndarray, np.ndarray]:
    """(S, 2, 3) segments of a posed NOCS box (12 edges, plus 3 axes) and their (S, 2, 3) colours."""
    corners = posed_box_corners(rt, extents)
    segments = [corners[BOX_EDGES]]
    colors = [np.tile(line_color(color), (12, 2, 1))]
    if axes:
        ends = transform_points(rt, np.vstack([np.zeros(3), np.diag(np.asarray(extents) / 2.0)]))
        segments.append(np.stack([np.repeat(ends[:1], 3, 0), ends[1:]], axis=1))
        colors.append(np.repeat(line_color(AXIS_COLORS)[:, None], 2, axis=1))
    return np.concatenate(segments).astype(np.float32), np.concatenate(colors)


class ScenePanel:
    """The 3D view of the current frame; call ``update`` with each prepared frame.

    Each shown detection also gets a faint filled box (``/scene/camera/det_<k>_pick``): clicking
    it calls the ``on_pick`` callbacks with the detection's index (lines cannot be clicked).
    """

    def __init__(self, server: viser.ViserServer, *, camera_to_world: np.ndarray | None):
        self._scene = server.scene
        self._camera_to_world = camera_to_world
        self._scene.add_frame("/scene", wxyz=_CAMERA_TO_Z_UP, show_axes=False)
        self._camera = self._scene.add_frame("/scene/camera", show_axes=False)
        self._points = None
        self._frustum = None
        self._boxes: list = []
        self._labels: list = []
        self._gt_boxes: list = []
        self._picks: list = []
        self._shapes: list = []
        self._fits: list = []
        self._shown: list[int] = []
        self._pick_callbacks: list = []
        self._world = self._trajectory = None
        self._server = server
        self._framed = False
        if camera_to_world is not None:
            self._world = self._scene.add_frame("/scene/world", axes_length=0.1, axes_radius=0.004)
            centres = camera_to_world[:, :3, 3]
            if len(centres) > 1:
                segments = np.stack([centres[:-1], centres[1:]], axis=1)
                self._trajectory = self._scene.add_line_segments(
                    "/scene/trajectory", segments, tuple(line_color((255, 160, 0))), thickness=3,
                    thickness_units="screen")

    def node_names(self) -> list[str]:
        """Names of the visible box nodes (detections first), for tests and debugging."""
        return [h.name for h in self._boxes + self._gt_boxes if h.visible]

    def cloud_names(self) -> list[str]:
        """Names of the visible per-detection clouds (NOCS shapes, then fit inliers)."""
        return [h.name for h in self._shapes + self._fits if h.visible]

    def on_pick(self, callback):
        """Decorator: ``callback(index)`` when the user clicks detection ``index``'s box in 3D."""
        self._pick_callbacks.append(callback)
        return callback

    def pick_slot(self, slot: int) -> None:
        """Act as if the k-th shown detection's box was clicked."""
        if slot < len(self._shown):
            for callback in self._pick_callbacks:
                callback(self._shown[slot])

    def _make_pick(self, slot: int):
        handle = self._scene.add_box(f"/scene/camera/det_{slot}_pick", color=(255, 255, 255),
                                     dimensions=(0.01, 0.01, 0.01), opacity=0.12, cast_shadow=False,
                                     receive_shadow=False, side="double")
        handle.on_click(lambda _event: self.pick_slot(slot))
        return handle

    @staticmethod
    def _place_pick(pick, obj) -> None:
        try:
            pose = ObjectPose.from_rt(obj.class_id, obj.rt, obj.extents)
        except ValueError:  # not a similarity (a broken prediction): nothing to click
            pick.visible = False
            return
        pick.wxyz = vtf.SO3.from_matrix(pose.rotation).wxyz
        pick.position = pose.translation
        pick.dimensions = tuple(float(v) for v in pose.size_m)
        pick.color = CLASS_COLORS.get(obj.class_id, (200, 200, 200))

    def _make_box(self, slot: int):
        return self._scene.add_line_segments(f"/scene/camera/det_{slot}", np.zeros((15, 2, 3)),
                                             np.zeros((15, 2, 3), np.uint8), thickness=3, thickness_units="screen")

    def _make_label(self, slot: int):
        return self._scene.add_label(f"/scene/camera/det_{slot}_label", "", font_screen_scale=LABEL_FONT_SCALE,
                                     anchor="bottom-left")

    def _make_gt_box(self, slot: int):
        return self._scene.add_line_segments(f"/scene/camera/gt_{slot}", np.zeros((12, 2, 3)),
                                             tuple(line_color(GT_COLOR)), thickness=1.5, thickness_units="screen")

    def _make_cloud(self, kind: str):
        def make(slot: int):
            return self._scene.add_point_cloud(
                f"/scene/camera/det_{slot}_{kind}", np.zeros((1, 3), np.float32), np.zeros((1, 3), np.uint8),
                point_size=0.003 if kind == "shape" else 0.004, point_shape="circle", point_shading="flat")
        return make

    def _set_object_clouds(self, prepared: PreparedFrame, dets: list[int], layers) -> None:
        """The NOCS shape and fit-inlier clouds of the shown detections (hidden where a layer is off)."""
        for pool, kind, layer in ((self._shapes, "shape", "NOCS shape"), (self._fits, "fit", "fit inliers")):
            clouds = [prepared.object_clouds[i] if i < len(prepared.object_clouds) else None for i in dets]
            wanted = len(dets) if layer in layers and any(c is not None for c in clouds) else 0
            self._pool(pool, wanted, self._make_cloud(kind))
            for k in range(wanted):
                cloud = clouds[k]
                points = None if cloud is None else (cloud.shape if kind == "shape" else cloud.observed)
                if points is None or not len(points):
                    pool[k].visible = False
                    continue
                colors = cloud.shape_colors if kind == "shape" else cloud.fit_colors
                # Replace both together: viser checks that colours match the points' count.
                pool[k].points, pool[k].colors = points, colors

    def _pool(self, pool: list, count: int, make) -> None:
        while len(pool) < count:
            pool.append(make(len(pool)))
        for k, handle in enumerate(pool):
            handle.visible = k < count

    def _set_points(self, prepared: PreparedFrame, on: bool, *, nocs: bool) -> None:
        if prepared.points is None:
            if self._points is not None:
                self._points.visible = False
            return
        colors = prepared.nocs_colors if nocs and prepared.nocs_colors is not None else prepared.colors
        if self._points is None:
            self._points = self._scene.add_point_cloud(
                "/scene/camera/points", prepared.points, colors, point_size=0.004,
                point_shape="square", point_shading="flat")
        else:
            self._points.points = prepared.points
            self._points.colors = colors
        self._points.visible = on

    def _set_frustum(self, prepared: PreparedFrame, on: bool) -> None:
        if prepared.frame is None:
            if self._frustum is not None:
                self._frustum.visible = False
            return
        k = prepared.frame.intrinsics
        if self._frustum is None:
            self._frustum = self._scene.add_camera_frustum(
                "/scene/camera/frustum", fov=2 * math.atan2(k.height / 2, k.fy), aspect=k.width / k.height,
                scale=0.05, color=(120, 120, 120), thickness=2, thickness_units="screen")
        self._frustum.visible = on

    def _frame_view(self, prepared: PreparedFrame) -> None:
        """Start new clients behind and above the first readable frame's camera, looking at its objects.

        The objects' middle is the GT boxes' mean centre when the frame has GT, else the cloud's
        median point; the view backs off by a third of its depth, so that what the frame's camera
        sees (a wider angle than the start view's) stays in view.
        """
        if prepared.gt is not None and len(prepared.gt):
            target = np.asarray(prepared.gt.rts)[:, :3, 3].mean(axis=0)
        elif len(prepared.points):
            target = np.median(prepared.points, axis=0).astype(np.float64)
        else:
            target = np.array([0.0, 0.0, 1.0])
        depth = max(float(target[2]), 0.1)
        to_scene = vtf.SE3.from_rotation(vtf.SO3(_CAMERA_TO_Z_UP))
        if self._camera_to_world is not None:
            to_scene = to_scene @ vtf.SE3.from_matrix(self._camera_to_world[prepared.index])
        camera = self._server.initial_camera
        camera.position = to_scene.apply(np.array([0.0, -0.3 * depth, -0.35 * depth]))
        camera.look_at = to_scene.apply(target)
        camera.up = (0.0, 0.0, 1.0)
        camera.fov = VIEW_FOV_RAD
        camera.near = 0.01
        self._framed = True

    def _set_labels(self, prepared: PreparedFrame, dets: list[int], selected: int | None) -> None:
        """Label slot k names detection ``dets[k]``; the layout goes selection first, then by score."""
        objects = prepared.predictions.objects
        order = sorted(range(len(dets)), key=lambda k: (dets[k] != selected, -objects[dets[k]].score))
        texts = [label_text(objects[dets[k]].class_id, objects[dets[k]].score) for k in order]
        positions = scene_label_positions([(objects[dets[k]].rt, objects[dets[k]].extents) for k in order], texts)
        for k, text, position in zip(order, texts, positions):
            label = self._labels[k]
            label.visible = position is not None
            if position is not None:
                label.position = position
                label.text = text

    def label_texts(self) -> list[str]:
        """Texts of the visible box labels, for tests and debugging."""
        return [h.text for h in self._labels if h.visible]

    def update(self, prepared: PreparedFrame, options: DisplayOptions) -> None:
        """Show ``prepared`` as ``options`` ask (an unreadable frame hides the frame's content)."""
        layers = options.layers
        if not self._framed and prepared.points is not None:
            self._frame_view(prepared)
        if self._camera_to_world is not None:
            pose = self._camera_to_world[prepared.index]
            self._camera.wxyz = vtf.SO3.from_matrix(pose[:3, :3]).wxyz
            self._camera.position = pose[:3, 3]
            self._world.visible = "trajectory" in layers
            if self._trajectory is not None:
                self._trajectory.visible = "trajectory" in layers
        self._set_points(prepared, "points" in layers, nocs="NOCS colours" in layers)
        self._set_frustum(prepared, "frustum" in layers)

        dets = shown_detections(prepared, options) if "detections" in layers else []
        self._pool(self._boxes, len(dets), self._make_box)
        self._pool(self._labels, len(dets) if "labels" in layers else 0, self._make_label)
        self._shown = dets
        self._pool(self._picks, len(dets), self._make_pick)
        for k, i in enumerate(dets):
            obj = prepared.predictions.objects[i]
            self._place_pick(self._picks[k], obj)
            selected = options.selected == i
            color = SELECTED_COLOR if selected else CLASS_COLORS.get(obj.class_id, (200, 200, 200))
            segments, colors = box_segments(obj.rt, obj.extents, color, axes=True)
            handle = self._boxes[k]
            handle.points, handle.colors = segments, colors
            handle.thickness = 6 if selected else 3
        if dets and "labels" in layers:
            self._set_labels(prepared, dets, options.selected)

        self._set_object_clouds(prepared, dets, layers)

        gts = shown_ground_truth(prepared, options) if "ground truth" in layers else []
        self._pool(self._gt_boxes, len(gts), self._make_gt_box)
        for k, j in enumerate(gts):
            segments, _ = box_segments(prepared.gt.rts[j], prepared.gt.scales[j], GT_COLOR, axes=False)
            self._gt_boxes[k].points = segments
