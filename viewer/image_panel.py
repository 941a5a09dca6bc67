"""The 2D panels: RGB with projected boxes and axes, NOCS (predicted | GT), NOCS error, mask, depth."""

from __future__ import annotations

import numpy as np
import viser

from nocs_studio.categories import CLASS_COLORS
from nocs_studio.overlays import draw_posed_box, nocs_error_to_rgb

from .display import DisplayOptions, shown_detections, shown_ground_truth
from .frame_cache import PreparedFrame
from .scene_panel import SELECTED_COLOR

GT_IMAGE_COLOR = (255, 255, 255)
"""GT boxes on the RGB panel: dashed white."""


def boxes_image(prepared: PreparedFrame, options: DisplayOptions) -> np.ndarray:
    """The panel-size colour image with the shown GT (dashed white) and detection boxes drawn on it."""
    image = prepared.rgb.copy()
    k = prepared.panel_intrinsics
    if "ground truth" in options.layers:
        for j in shown_ground_truth(prepared, options):
            draw_posed_box(image, prepared.gt.rts[j], prepared.gt.scales[j], k, color=GT_IMAGE_COLOR,
                           thickness=1, dashed=True, axes=False)
    if "detections" in options.layers:
        for i in shown_detections(prepared, options):
            obj = prepared.predictions.objects[i]
            selected = options.selected == i
            color = SELECTED_COLOR if selected else CLASS_COLORS.get(obj.class_id, (200, 200, 200))
            draw_posed_box(image, obj.rt, obj.extents, k, color=color, thickness=3 if selected else 2)
    return image


def _pair(left: np.ndarray | None, right: np.ndarray | None) -> np.ndarray | None:
    parts = [p for p in (left, right) if p is not None]
    if not parts:
        return None
    gap = np.full((parts[0].shape[0], 4, 3), 255, np.uint8)
    return np.concatenate([parts[0], gap, parts[1]], axis=1) if len(parts) == 2 else parts[0]


def nocs_error_image(prepared: PreparedFrame) -> np.ndarray | None:
    """Per-pixel NOCS error of the predicted against the GT map (panel size), when both exist."""
    if prepared.pred_nocs_rgb is None or prepared.gt_nocs_rgb is None:
        return None
    pred = prepared.pred_nocs_rgb.astype(np.float32) / 255.0
    gt = prepared.gt_nocs_rgb.astype(np.float32) / 255.0
    both = prepared.pred_nocs_rgb.any(axis=-1) & prepared.gt_nocs_rgb.any(axis=-1)
    error = np.where(both, np.linalg.norm(pred - gt, axis=-1), np.nan)
    return nocs_error_to_rgb(error)


class ImagePanel:
    """GUI images updated in place on each frame."""

    def __init__(self, server: viser.ViserServer):
        gui = server.gui
        blank = np.zeros((8, 8, 3), np.uint8)
        with gui.add_folder("Images"):
            self.rgb = gui.add_image(blank, label="RGB + boxes (GT dashed)", format="jpeg")
            self.nocs = gui.add_image(blank, label="NOCS: predicted | GT", format="png")
            self.nocs_error = gui.add_image(blank, label="NOCS error", format="png", visible=False)
            self.mask = gui.add_image(blank, label="GT masks", format="png")
            self.depth = gui.add_image(blank, label="Depth", format="jpeg")

    def update(self, prepared: PreparedFrame, options: DisplayOptions) -> None:
        """Show the frame's images (an unreadable frame blanks them)."""
        if prepared.frame is None:
            for handle in (self.rgb, self.nocs, self.mask, self.depth):
                handle.image = np.zeros((8, 8, 3), np.uint8)
            self.nocs_error.visible = False
            return
        self.rgb.image = boxes_image(prepared, options)
        self.depth.image = prepared.depth_rgb
        nocs = _pair(prepared.pred_nocs_rgb, prepared.gt_nocs_rgb)
        self.nocs.visible = nocs is not None
        if nocs is not None:
            self.nocs.image = nocs
        error = nocs_error_image(prepared)
        self.nocs_error.visible = error is not None
        if error is not None:
            self.nocs_error.image = error
        self.mask.visible = prepared.mask_rgb is not None
        if prepared.mask_rgb is not None:
            self.mask.image = prepared.mask_rgb
