"""The annotation mode's 3D scene: the frame's cloud and camera in the labels' world, object boxes, the gizmo.

Everything hangs under ``/annotation`` (the labels' world frame turned so that up is viser's +z);
node names (stable, for tests): ``/annotation/points`` (the current frame's depth points, world
frame), ``/annotation/camera`` (its frustum), ``/annotation/obj_<k>`` (the k-th object's box),
``/annotation/gizmo`` (the transform controls of the selected object).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import viser
import viser.transforms as vtf

from nocs_studio.categories import CLASS_COLORS
from nocs_studio.geometry import backproject, transform_points

from .annotation_geometry import pick_along_ray, rotation_to_z_up
from .scene_panel import SELECTED_COLOR, box_segments

ClickCallback = Callable[[np.ndarray, np.ndarray], None]
"""``callback(origin, direction)``: a click's ray in the labels' world frame."""
GizmoCallback = Callable[[np.ndarray, str], None]
"""``callback(world_pose 4x4, phase)`` while the gizmo is dragged (phase ``"update"`` / ``"end"``)."""


class AnnotationScene:
    """The 3D view of the annotation mode.

    Args:
        server: the viser server.
        up: (3,) the labels' world up (shown as +z).
        point_budget: most points of the shown cloud (picking uses every depth pixel).
    """

    def __init__(self, server: viser.ViserServer, *, up: np.ndarray, point_budget: int = 60_000):
        self._scene = server.scene
        self._server = server
        self.to_display = rotation_to_z_up(up)
        self.point_budget = point_budget
        self._scene.add_frame("/annotation", wxyz=vtf.SO3.from_matrix(self.to_display).wxyz, show_axes=False)
        self._points = None
        self._frustum = None
        self._boxes: list = []
        self._gizmo = None
        self._click_callbacks: list[ClickCallback] = []
        self._gizmo_callbacks: list[GizmoCallback] = []
        self._pick_points = np.zeros((0, 3))
        self._pick_pixels = (np.zeros(0, int), np.zeros(0, int))

        @self._scene.on_click()
        def _(event) -> None:
            origin, direction = self.ray_to_world(event.ray_origin, event.ray_direction)
            for callback in list(self._click_callbacks):
                callback(origin, direction)

    # -- frame ----------------------------------------------------------------------------------

    def set_frame(self, depth_m: np.ndarray, rgb: np.ndarray, intrinsics, camera_to_world: np.ndarray) -> None:
        """Show a frame's depth points in the world, and keep them all for picking."""
        points, (rows, cols) = backproject(depth_m, intrinsics)
        world = transform_points(camera_to_world, points)
        self._pick_points, self._pick_pixels = world, (rows, cols)
        step = max(1, -(-len(world) // self.point_budget))
        shown = world[::step].astype(np.float32)
        colors = rgb[rows[::step], cols[::step]]
        if not len(shown):
            shown, colors = np.zeros((1, 3), np.float32), np.zeros((1, 3), np.uint8)
        if self._points is None:
            self._points = self._scene.add_point_cloud("/annotation/points", shown, colors, point_size=0.003,
                                                       point_shape="square", point_shading="flat")
        else:
            self._points.points, self._points.colors = shown, colors  # together: viser checks their counts
        wxyz = vtf.SO3.from_matrix(camera_to_world[:3, :3]).wxyz
        if self._frustum is None:
            self._frustum = self._scene.add_camera_frustum(
                "/annotation/camera", fov=2 * math.atan2(intrinsics.height / 2, intrinsics.fy),
                aspect=intrinsics.width / intrinsics.height, scale=0.05, color=(120, 120, 120),
                thickness=2, thickness_units="screen", wxyz=wxyz, position=camera_to_world[:3, 3])
        else:
            self._frustum.wxyz, self._frustum.position = wxyz, camera_to_world[:3, 3]

    def pick(self, origin: np.ndarray, direction: np.ndarray) -> tuple[float, float] | None:
        """The (u, v) pixel of the current frame whose depth point a world ray meets first, or None."""
        index = pick_along_ray(self._pick_points, origin, direction)
        if index is None:
            return None
        rows, cols = self._pick_pixels
        return float(cols[index]), float(rows[index])

    def ray_to_world(self, origin, direction) -> tuple[np.ndarray, np.ndarray]:
        """A viser (display) ray in the labels' world frame."""
        back = self.to_display.T
        return back @ np.asarray(origin, dtype=np.float64), back @ np.asarray(direction, dtype=np.float64)

    def to_display_point(self, world_point: np.ndarray) -> np.ndarray:
        """A world point in viser's coordinates (where the browser draws it)."""
        return self.to_display @ np.asarray(world_point, dtype=np.float64)

    def on_click(self, callback: ClickCallback) -> ClickCallback:
        """Decorator: ``callback(origin, direction)`` (world frame) for each click in the 3D view."""
        self._click_callbacks.append(callback)
        return callback

    # -- objects --------------------------------------------------------------------------------

    def set_boxes(self, boxes: list[tuple[np.ndarray, np.ndarray, int, bool]]) -> None:
        """Show boxes: ``(world_pose 4x4, size_m (3,), class_id, selected)`` each."""
        while len(self._boxes) < len(boxes):
            self._boxes.append(self._scene.add_line_segments(
                f"/annotation/obj_{len(self._boxes)}", np.zeros((15, 2, 3)), np.zeros((15, 2, 3), np.uint8),
                thickness=3, thickness_units="screen"))
        for k, handle in enumerate(self._boxes):
            handle.visible = k < len(boxes)
            if k < len(boxes):
                pose, size, class_id, selected = boxes[k]
                color = SELECTED_COLOR if selected else CLASS_COLORS.get(class_id, (200, 200, 200))
                handle.points, handle.colors = box_segments(pose, size, color, axes=True)
                handle.thickness = 5 if selected else 3

    def box_names(self) -> list[str]:
        """Names of the visible box nodes (tests)."""
        return [h.name for h in self._boxes if h.visible]

    # -- gizmo ----------------------------------------------------------------------------------

    def on_gizmo(self, callback: GizmoCallback) -> GizmoCallback:
        """Decorator: ``callback(world_pose, phase)`` while the selected object's gizmo is dragged."""
        self._gizmo_callbacks.append(callback)
        return callback

    def set_gizmo(self, world_pose: np.ndarray | None, *, scale: float = 0.2) -> None:
        """Put the gizmo on a pose (None hides it)."""
        if world_pose is None:
            if self._gizmo is not None:
                self._gizmo.visible = False
            return
        if self._gizmo is None:
            self._gizmo = self._scene.add_transform_controls("/annotation/gizmo", scale=scale, depth_test=False)

            @self._gizmo.on_update
            def _(event) -> None:
                if event.phase == "start":
                    return
                pose = self.gizmo_pose()
                for callback in list(self._gizmo_callbacks):
                    callback(pose, event.phase)

        self._gizmo.scale = scale
        self._gizmo.wxyz = vtf.SO3.from_matrix(world_pose[:3, :3]).wxyz
        self._gizmo.position = world_pose[:3, 3]
        self._gizmo.visible = True

    def gizmo_pose(self) -> np.ndarray | None:
        """The gizmo's current 4x4 world pose (None when there is none)."""
        if self._gizmo is None:
            return None
        pose = np.eye(4)
        pose[:3, :3] = vtf.SO3(np.asarray(self._gizmo.wxyz)).as_matrix()
        pose[:3, 3] = self._gizmo.position
        return pose

    def initial_view(self, eye_world: np.ndarray, target_world: np.ndarray) -> None:
        """Start new clients at ``eye_world`` looking at ``target_world`` (world points), up +z."""
        camera = self._server.initial_camera
        camera.position = self.to_display_point(eye_world)
        camera.look_at = self.to_display_point(target_world)
        camera.up = (0.0, 0.0, 1.0)
        camera.near = 0.01
