"""2D overlays without a UI: posed boxes and axes on an image, NOCS maps, depth, masks, NOCS error.

Every function returns a new uint8 RGB image (or draws into the one it is given, where the name
says ``draw_``); the viewer shows them, the report writers can save them.
"""

from __future__ import annotations

import cv2
import numpy as np

from .geometry import BOX_EDGES, Intrinsics, posed_box_corners, project, transform_points

AXIS_COLORS = ((255, 0, 0), (0, 255, 0), (0, 0, 255))
"""RGB colour of the drawn x, y, z axes."""

_NO_DATA = (0, 0, 0)


def _clip_segment(p: np.ndarray, q: np.ndarray, width: int, height: int) -> tuple | None:
    """Integer end points of the segment p-q clipped to the image, or None when it misses it."""
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        return None  # an end behind the camera: skip rather than draw a wrapped line
    # cv2.clipLine needs ints; keep huge coordinates bounded so int conversion cannot overflow.
    bound = 4.0 * max(width, height)
    a = tuple(int(round(v)) for v in np.clip(p, -bound, bound))
    b = tuple(int(round(v)) for v in np.clip(q, -bound, bound))
    inside, a, b = cv2.clipLine((0, 0, width, height), a, b)
    return (a, b) if inside else None


def _draw_segment(image: np.ndarray, p, q, color, thickness: int, *, dashed: bool, antialias: bool) -> None:
    height, width = image.shape[:2]
    clipped = _clip_segment(np.asarray(p, float), np.asarray(q, float), width, height)
    if clipped is None:
        return
    a, b = clipped
    color = tuple(int(c) for c in color)
    line_type = cv2.LINE_AA if antialias else cv2.LINE_8
    if not dashed:
        cv2.line(image, a, b, color, thickness, line_type)
        return
    length = float(np.hypot(b[0] - a[0], b[1] - a[1]))
    dash = 6.0
    steps = max(1, int(length // dash))
    for i in range(0, steps, 2):  # every other piece of ``dash`` pixels
        s, e = i / steps, min(1.0, (i + 1) / steps)
        start = (int(round(a[0] + (b[0] - a[0]) * s)), int(round(a[1] + (b[1] - a[1]) * s)))
        end = (int(round(a[0] + (b[0] - a[0]) * e)), int(round(a[1] + (b[1] - a[1]) * e)))
        cv2.line(image, start, end, color, thickness, line_type)


def draw_posed_box(
    image: np.ndarray,
    rt: np.ndarray,
    extents: np.ndarray,
    intrinsics: Intrinsics,
    *,
    color: tuple[int, int, int],
    thickness: int = 2,
    dashed: bool = False,
    axes: bool = True,
    antialias: bool = True,
) -> np.ndarray:
    """Draw a NOCS box posed by ``rt`` (4x4) and, optionally, its x/y/z axes into ``image``.

    The axes start at the box centre and reach the centre of the +x, +y, +z faces, in red,
    green and blue. ``intrinsics`` must describe ``image`` (use ``Intrinsics.scaled`` for a
    resized image). Edges with an end behind the camera are left out.

    Args:
        image: (H, W, 3) uint8 RGB, drawn into in place.
        rt: (4, 4) pose [[s R, t], [0, 0, 0, 1]].
        extents: (3,) NOCS box extents.
        intrinsics: the camera of ``image``.
        color: RGB colour of the box edges.
        thickness: line width in pixels.
        dashed: dashed edges (the viewer draws ground truth this way).
        axes: also draw the axes.
        antialias: smooth lines (off: exact colours, e.g. for masks of what was drawn).

    Returns:
        ``image``.
    """
    pixels = project(posed_box_corners(rt, extents), intrinsics)
    for i, j in BOX_EDGES:
        _draw_segment(image, pixels[i], pixels[j], color, thickness, dashed=dashed, antialias=antialias)
    if axes:
        half = np.asarray(extents, dtype=np.float64) / 2.0
        ends = np.vstack([np.zeros(3), np.diag(half)])
        centre, *tips = project(transform_points(rt, ends), intrinsics)
        for tip, axis_color in zip(tips, AXIS_COLORS):
            _draw_segment(image, centre, tip, axis_color, thickness, dashed=False, antialias=antialias)
    return image


def nocs_to_rgb(nocs: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) NOCS coordinates in [0, 1] as an RGB image (x -> R, y -> G, z -> B).

    Pixels outside ``mask`` (when given) are black. Values are clipped to [0, 1] and rounded.
    """
    nocs = np.asarray(nocs, dtype=np.float32)
    rgb = np.floor(np.clip(nocs, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if mask is not None:
        rgb[~np.asarray(mask, dtype=bool)] = _NO_DATA
    return rgb


def _colormap(values01: np.ndarray, valid: np.ndarray, colormap: int) -> np.ndarray:
    levels = np.floor(np.clip(values01, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    rgb = cv2.applyColorMap(levels, colormap)[:, :, ::-1].copy()
    rgb[~valid] = _NO_DATA
    return rgb


def depth_to_rgb(
    depth_m: np.ndarray, *, min_m: float | None = None, max_m: float | None = None
) -> np.ndarray:
    """Depth (H, W) in metres as a turbo colour map (near blue, far red); no depth is black.

    Args:
        depth_m: depth, 0 or non-finite where unknown.
        min_m: depth at the low end of the map (default: the smallest valid depth).
        max_m: depth at the high end of the map (default: the largest valid depth).
    """
    depth_m = np.asarray(depth_m, dtype=np.float32)
    valid = np.isfinite(depth_m) & (depth_m > 0)
    if not np.any(valid):
        return np.zeros(depth_m.shape + (3,), dtype=np.uint8)
    lo = float(depth_m[valid].min()) if min_m is None else float(min_m)
    hi = float(depth_m[valid].max()) if max_m is None else float(max_m)
    span = hi - lo if hi > lo else 1.0
    return _colormap((np.where(valid, depth_m, lo) - lo) / span, valid, cv2.COLORMAP_TURBO)


def draw_mask_outlines(
    image: np.ndarray,
    masks: list[np.ndarray],
    colors: list[tuple[int, int, int]],
    *,
    thickness: int = 2,
) -> np.ndarray:
    """Draw the outline of each (H, W) bool mask in its colour into ``image`` (in place; returned)."""
    for mask, color in zip(masks, colors):
        contours, _ = cv2.findContours(np.asarray(mask, dtype=np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(image, contours, -1, tuple(int(c) for c in color), thickness)
    return image


def nocs_error(pred_nocs: np.ndarray, gt_nocs: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per-pixel Euclidean NOCS error (H, W) float32 inside ``mask``, NaN outside."""
    diff = np.asarray(pred_nocs, dtype=np.float32) - np.asarray(gt_nocs, dtype=np.float32)
    error = np.linalg.norm(diff, axis=-1)
    error[~np.asarray(mask, dtype=bool)] = np.nan
    return error


def nocs_error_to_rgb(error: np.ndarray, *, max_error: float = 0.2) -> np.ndarray:
    """A NOCS error map (from ``nocs_error``) as colour: 0 dark, ``max_error`` and more bright.

    NaN (no ground truth or no prediction) is black. The default 0.2 NOCS units is about a fifth
    of the object's diagonal, past which the exact amount no longer helps to see what is wrong.
    """
    error = np.asarray(error, dtype=np.float32)
    valid = np.isfinite(error)
    return _colormap(np.where(valid, error, 0.0) / max_error, valid, cv2.COLORMAP_INFERNO)


GT_BOX_COLOR = (255, 255, 255)
"""Ground-truth 2D boxes on a detections overlay: thin white."""


def detections_overlay(
    rgb: np.ndarray,
    detections,
    intrinsics: Intrinsics,
    *,
    score_threshold: float = 0.5,
    gt_boxes_xyxy: np.ndarray | None = None,
) -> np.ndarray:
    """A copy of ``rgb`` with the detections at ``score >= score_threshold``: 2D box, projected 3D
    box (when posed) and a ``class score`` label, in the class colour; GT 2D boxes thin white.

    What a user looks at to judge a model on real frames (``nocs-studio predict --overlays``).
    """
    from .categories import CLASS_COLORS

    image = np.ascontiguousarray(rgb, dtype=np.uint8).copy()
    for x1, y1, x2, y2 in np.asarray(gt_boxes_xyxy if gt_boxes_xyxy is not None else np.zeros((0, 4))).reshape(-1, 4):
        cv2.rectangle(image, (int(x1), int(y1)), (int(x2), int(y2)), GT_BOX_COLOR, 1, cv2.LINE_AA)
    shown = sorted((d for d in detections if d.score >= score_threshold), key=lambda d: -d.score)
    for detection in reversed(shown):  # the best drawn last, on top of weaker ones at the same place
        color = CLASS_COLORS.get(detection.class_id, (200, 200, 200))
        if detection.pose is not None:
            draw_posed_box(image, detection.pose.rt, detection.pose.extents, intrinsics, color=color, thickness=1)
        x1, y1, x2, y2 = (int(round(v)) for v in np.asarray(detection.box_xyxy))
        cv2.rectangle(image, (x1, y1), (x2, y2), color, 2, cv2.LINE_AA)
    draw_detection_labels(image, shown, intrinsics)
    return image


LABEL_FONT = cv2.FONT_HERSHEY_SIMPLEX
LABEL_SCALE = 0.45
LABEL_PAD = 2


def readable_text_color(background) -> tuple[int, int, int]:
    """Black or white, whichever reads better on ``background`` (RGB)."""
    r, g, b = background
    return (0, 0, 0) if 0.299 * r + 0.587 * g + 0.114 * b > 140 else (255, 255, 255)


def draw_detection_labels(image: np.ndarray, detections, intrinsics: Intrinsics) -> np.ndarray:
    """``class score`` labels above the detections' 2D boxes, in the given order (best first), none
    overlapping another (``label_layout.place_labels``; one without a free place is left out)."""
    from .categories import CLASS_COLORS
    from .label_layout import label_text, place_labels

    texts = [label_text(d.class_id, d.score) for d in detections]
    sizes = []
    for text in texts:
        (w, h), baseline = cv2.getTextSize(text, LABEL_FONT, LABEL_SCALE, 1)
        sizes.append((w + 2 * LABEL_PAD, h + baseline + 2 * LABEL_PAD))
    anchors = [np.asarray(d.box_xyxy, np.float64)[:2] for d in detections]
    rects = place_labels(np.array(anchors).reshape(-1, 2), np.array(sizes).reshape(-1, 2),
                         bounds=(0, 0, intrinsics.width, intrinsics.height), gap=1)
    for detection, text, rect in zip(detections, texts, rects):
        if rect is None:
            continue
        x0, y0, x1, y1 = (int(round(v)) for v in rect)
        color = CLASS_COLORS.get(detection.class_id, (200, 200, 200))
        cv2.rectangle(image, (x0, y0), (x1 - 1, y1 - 1), color, thickness=-1)
        (_, h), _ = cv2.getTextSize(text, LABEL_FONT, LABEL_SCALE, 1)
        cv2.putText(image, text, (x0 + LABEL_PAD, y0 + LABEL_PAD + h), LABEL_FONT, LABEL_SCALE,
                    readable_text_color(color), 1, cv2.LINE_AA)
    return image
