"""Detection labels that do not overlap: short text, and a greedy placement of their rectangles.

The same placement serves the 2D panel (pixels, exact text sizes from OpenCV) and the 3D scene
(normalised image coordinates of the frame's camera, with viser's screen-size labels estimated),
so that two boxes at nearly the same place get two readable labels, one above the other, instead
of one garbled one. Labels are placed best score first; one that finds no free place within a few
steps is left out (its detection is still in the object table).
"""

from __future__ import annotations

import numpy as np

from nocs_studio.categories import CLASS_NAMES

MAX_STEPS = 6
"""How many label heights a label may move up or down from its anchor before it is left out."""


def label_text(class_id: int, score: float) -> str:
    """A detection's label, e.g. ``bowl 0.31``."""
    return f"{CLASS_NAMES[class_id]} {score:.2f}"


def overlaps(a, b, *, gap: float = 0.0) -> bool:
    """Whether rectangles ``(x0, y0, x1, y1)`` ``a`` and ``b`` intersect (or come closer than ``gap``)."""
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def place_labels(
    anchors: np.ndarray,
    sizes: np.ndarray,
    *,
    bounds: tuple[float, float, float, float] | None = None,
    gap: float = 0.0,
    max_steps: int = MAX_STEPS,
) -> list[tuple[float, float, float, float] | None]:
    """Rectangles for labels, in the given order, none overlapping another.

    Each label prefers to sit just above its anchor, its bottom-left corner there (y grows
    downwards, as in an image); when that place is taken it tries one label height higher,
    then lower, and so on up to ``max_steps`` heights away.

    Args:
        anchors: (N, 2) the points the labels belong to (e.g. a box's top-left corner).
        sizes: (N, 2) label widths and heights.
        bounds: ``(x0, y0, x1, y1)`` the labels must stay inside (shifted in when they stick
            out), or None.
        gap: the least free space between two labels.
        max_steps: see above.

    Returns:
        Per label, its rectangle ``(x0, y0, x1, y1)``, or None when it found no free place.
    """
    placed: list[tuple[float, float, float, float]] = []
    out: list[tuple[float, float, float, float] | None] = []
    offsets = [0] + [s for k in range(1, max_steps + 1) for s in (-k, k)]
    for (ax, ay), (w, h) in zip(np.asarray(anchors, float), np.asarray(sizes, float)):
        found = None
        for step in offsets:
            x0, y0 = ax, ay - h + step * (h + gap)
            if bounds is not None:
                x0 = min(max(x0, bounds[0]), bounds[2] - w)
                if y0 < bounds[1] or y0 + h > bounds[3]:
                    continue
            rect = (x0, y0, x0 + w, y0 + h)
            if not any(overlaps(rect, other, gap=gap) for other in placed):
                found = rect
                break
        if found is not None:
            placed.append(found)
        out.append(found)
    return out
