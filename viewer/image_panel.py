"""The 2D panels: RGB with projected boxes, axes and labels, NOCS (predicted | GT) at the top of the
panel; NOCS error, GT masks and depth in a folded folder below."""

from __future__ import annotations

import cv2
import numpy as np
import viser

from nocs_studio.categories import CLASS_COLORS
from nocs_studio.geometry import posed_box_corners, project
from nocs_studio.label_layout import label_text, place_labels
from nocs_studio.overlays import draw_posed_box, nocs_error_to_rgb, readable_text_color

from .display import DisplayOptions, shown_detections, shown_ground_truth
from .frame_cache import PreparedFrame
from .scene_panel import SELECTED_COLOR

GT_IMAGE_COLOR = (255, 255, 255)
"""GT boxes on the RGB panel: dashed white."""
LABEL_FONT = cv2.FONT_HERSHEY_SIMPLEX
LABEL_SCALE = 0.4
LABEL_PAD = 2
"""Pixels of background around a label's text."""


def detection_labels(prepared: PreparedFrame, options: DisplayOptions) -> list[tuple[int, str, tuple]]:
    """The labels of the shown detections on the RGB panel: ``(index, text, (x0, y0, x1, y1))``.

    A label sits above the top-left corner of its box's projection; labels are placed best score
    first, none overlapping another (``label_layout.place_labels``); one with no free place nearby
    is left out.
    """
    if "detections" not in options.layers or "labels" not in options.layers:
        return []
    k = prepared.panel_intrinsics
    found = []
    for i in shown_detections(prepared, options):
        obj = prepared.predictions.objects[i]
        pixels = project(posed_box_corners(obj.rt, obj.extents), k)
        if not np.all(np.isfinite(pixels)):
            continue  # a corner behind the camera: no place to pin the label to
        anchor = np.clip(pixels.min(axis=0), 0, (k.width - 1, k.height - 1))
        found.append((obj.score, i, label_text(obj.class_id, obj.score), anchor))
    found.sort(key=lambda f: (f[1] != options.selected, -f[0]))  # the selection, then best score first
    sizes = []
    for _, _, text, _ in found:
        (w, h), baseline = cv2.getTextSize(text, LABEL_FONT, LABEL_SCALE, 1)
        sizes.append((w + 2 * LABEL_PAD, h + baseline + 2 * LABEL_PAD))
    rects = place_labels(np.array([f[3] for f in found]).reshape(-1, 2), np.array(sizes).reshape(-1, 2),
                         bounds=(0, 0, k.width, k.height), gap=1)
    return [(i, text, tuple(int(round(v)) for v in rect))
            for (_, i, text, _), rect in zip(found, rects) if rect is not None]


def draw_labels(image: np.ndarray, prepared: PreparedFrame, labels: list[tuple[int, str, tuple]], *,
                selected: int | None) -> np.ndarray:
    """Draw ``labels`` (from ``detection_labels``) into ``image``: text on its box's colour."""
    for i, text, (x0, y0, x1, y1) in labels:
        obj = prepared.predictions.objects[i]
        color = SELECTED_COLOR if selected == i else CLASS_COLORS.get(obj.class_id, (200, 200, 200))
        cv2.rectangle(image, (x0, y0), (x1 - 1, y1 - 1), color, thickness=-1)
        (_, h), baseline = cv2.getTextSize(text, LABEL_FONT, LABEL_SCALE, 1)
        cv2.putText(image, text, (x0 + LABEL_PAD, y0 + LABEL_PAD + h), LABEL_FONT, LABEL_SCALE,
                    readable_text_color(color), 1, cv2.LINE_AA)
    return image


def boxes_image(prepared: PreparedFrame, options: DisplayOptions) -> np.ndarray:
    """The panel-size colour image with the shown GT (dashed white) and detection boxes and labels drawn on it."""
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
        draw_labels(image, prepared, detection_labels(prepared, options), selected=options.selected)
    return image


def _placeholder(like: np.ndarray, text: str) -> np.ndarray:
    """A dark image of ``like``'s size with ``text`` in the middle."""
    image = np.full_like(like, 60)
    (w, h), _ = cv2.getTextSize(text, LABEL_FONT, LABEL_SCALE, 1)
    origin = ((image.shape[1] - w) // 2, (image.shape[0] + h) // 2)
    cv2.putText(image, text, origin, LABEL_FONT, LABEL_SCALE, (200, 200, 200), 1, cv2.LINE_AA)
    return image


def nocs_pair(pred: np.ndarray | None, gt: np.ndarray | None, *, pending: bool) -> np.ndarray | None:
    """Predicted and GT NOCS side by side; a missing one is a placeholder saying why, so that the
    pair keeps its (half-height) size in the panel. None when neither exists."""
    if pred is None and gt is None:
        return None
    if pred is None:
        pred = _placeholder(gt, "the model is running..." if pending else "no predicted NOCS")
    if gt is None:
        gt = _placeholder(pred, "no GT NOCS")
    gap = np.full((pred.shape[0], 4, 3), 255, np.uint8)
    return np.concatenate([pred, gap, gt], axis=1)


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
    """GUI images updated in place on each frame: the boxes and the NOCS maps where the panel is
    now (the top, so that they show without scrolling), the others in a folded folder."""

    def __init__(self, server: viser.ViserServer):
        gui = server.gui
        blank = np.zeros((8, 8, 3), np.uint8)
        self.rgb = gui.add_image(blank, label="RGB + boxes (GT dashed)", format="jpeg")
        self.nocs = gui.add_image(blank, label="NOCS: predicted | GT", format="png")
        with gui.add_folder("More images", expand_by_default=False):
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
        pending = prepared.predictions is not None and prepared.predictions.pending
        nocs = nocs_pair(prepared.pred_nocs_rgb, prepared.gt_nocs_rgb, pending=pending)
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
