"""The review overlays of one frame: the labels rendered into it (mask outlines, projected boxes, NOCS map).

The labels are rendered by the engine (``annotate.propagate`` over a one-frame sequence, so a
per-frame pose override applies exactly as in the export); the object models (scan or class
template) are kept between frames and rebuilt only when an object's class, size or mesh changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from annotate.labels import Labels
from annotate.propagate import label_objects, object_model, propagate
from annotate.render_labels import LabelObject, RenderedLabels
from nocs_studio.categories import CLASS_COLORS
from nocs_studio.frames import Frame, Sequence
from nocs_studio.overlays import draw_mask_outlines, draw_posed_box, nocs_to_rgb

from .scene_panel import SELECTED_COLOR


@dataclass(frozen=True)
class FrameOverlay:
    """A frame's labels as shown in the review panel.

    Attributes:
        object_ids: the store ids of the rendered objects, in render order (rejected ones left out).
        rendered: the engine's labels of the frame (None when there is no object to render).
        rgb: (h, w, 3) the frame's colour image with mask outlines and projected boxes.
        nocs: (h, w, 3) the rendered NOCS map (black where no object shows).
    """

    object_ids: tuple[str, ...]
    rendered: RenderedLabels | None
    rgb: np.ndarray
    nocs: np.ndarray

    def pixels(self, object_id: str) -> int:
        """Visible pixels of an object in this frame (0 when not rendered)."""
        if self.rendered is None or object_id not in self.object_ids:
            return 0
        return self.rendered.pixel_counts[self.object_ids.index(object_id)]


class OverlayRenderer:
    """Renders ``FrameOverlay``s, keeping each object's model while its class, size and mesh stay.

    Args:
        base_dir: the project folder (relative mesh paths start there).
        panel_width: width of the overlay images (larger frames are shrunk).
    """

    def __init__(self, *, base_dir, panel_width: int = 320):
        self.base_dir = base_dir
        self.panel_width = panel_width
        self._models: dict[str, tuple[tuple, object]] = {}

    def _objects(self, labels: Labels) -> tuple[list[LabelObject], list[str]]:
        models = {}
        for oid, label in labels.objects.items():
            key = (label.class_id, tuple(np.round(label.size_m, 9)), label.mesh_path)
            cached = self._models.get(oid)
            if cached is None or cached[0] != key:
                cached = (key, object_model(label, base_dir=self.base_dir))
                self._models[oid] = cached
            models[oid] = cached[1]
        for gone in set(self._models) - set(labels.objects):
            del self._models[gone]
        objects = label_objects(labels, models=models, base_dir=self.base_dir)
        # label_objects keeps creation order and drops rejected objects: the same filter here
        ids = [oid for oid, label in labels.objects.items() if label.status != "rejected"]
        return objects, ids

    def render(self, frame: Frame, frame_id: str, camera_to_world: np.ndarray, labels: Labels, *,
               selected: str | None = None) -> FrameOverlay:
        """The overlay of ``frame`` (id ``frame_id``, seen from ``camera_to_world``) under ``labels``."""
        objects, ids = self._objects(labels)
        rgb = frame.rgb.copy()
        nocs = np.zeros_like(frame.rgb)
        rendered = None
        if objects:
            one = Sequence([frame_id], lambda _index: frame, camera_to_world=camera_to_world[None])
            _, _, rendered = next(propagate(objects, one, camera_to_world[None], labels=labels))
            colors = [SELECTED_COLOR if oid == selected else CLASS_COLORS.get(o.class_id, (200, 200, 200))
                      for oid, o in zip(ids, objects)]
            masks = [rendered.instance_ids == o.instance_id for o in objects]
            draw_mask_outlines(rgb, masks, colors, thickness=1)
            for pose, color in zip(rendered.poses, colors):
                draw_posed_box(rgb, pose.rt, pose.extents, frame.intrinsics, color=color, thickness=1)
            nocs = nocs_to_rgb(rendered.nocs, rendered.instance_ids > 0)
        return FrameOverlay(tuple(ids), rendered, self._fit(rgb, nearest=False), self._fit(nocs, nearest=True))

    def _fit(self, image: np.ndarray, *, nearest: bool) -> np.ndarray:
        h, w = image.shape[:2]
        if w <= self.panel_width:
            return image
        size = (self.panel_width, max(1, round(h * self.panel_width / w)))
        return cv2.resize(image, size, interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_AREA)
