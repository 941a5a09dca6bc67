"""NOCS categories: ids, names, symmetry, colours and canonical frame conventions.

Canonical (NOCS) frame, shared by every category and by ShapeNet's aligned models: y up, the tight
bounding box centred at (0.5, 0.5, 0.5) with its diagonal scaled to 1. Per category, the parts
that break symmetry point in fixed directions (NOCS - 0.5 coordinates):

- mug: handle towards +x;
- laptop: hinge along the x axis at the back (-z), keyboard front edge towards +z;
- camera: lens pointing towards +z;
- bottle, bowl, can: rotationally symmetric about y (any yaw is the same object).
"""

from __future__ import annotations

CLASS_NAMES: tuple[str, ...] = ("BG", "bottle", "bowl", "camera", "can", "laptop", "mug")
"""Class names indexed by class id (0 is background / distractor)."""

OBJECT_CLASS_IDS: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
CLASS_IDS: dict[str, int] = {name: i for i, name in enumerate(CLASS_NAMES)}

BOTTLE, BOWL, CAMERA, CAN, LAPTOP, MUG = OBJECT_CLASS_IDS

SYMMETRIC_CLASS_IDS: frozenset[int] = frozenset({BOTTLE, BOWL, CAN})
"""Classes symmetric about the NOCS y axis; a mug joins them when its handle is not visible."""

CLASS_COLORS: dict[int, tuple[int, int, int]] = {
    1: (230, 25, 75),    # bottle: red
    2: (60, 180, 75),    # bowl: green
    3: (0, 130, 200),    # camera: blue
    4: (245, 130, 48),   # can: orange
    5: (145, 30, 180),   # laptop: purple
    6: (240, 50, 230),   # mug: magenta
}
"""Display colour (RGB, 0-255) per class, used by plots and the viewer."""


def class_name(class_id: int) -> str:
    """Name of a class id; raises ``ValueError`` for an unknown id."""
    if not 0 <= int(class_id) < len(CLASS_NAMES):
        raise ValueError(f"unknown NOCS class id {class_id} (expected 0..{len(CLASS_NAMES) - 1})")
    return CLASS_NAMES[int(class_id)]


def is_symmetric(class_id: int, handle_visible: bool = True) -> bool:
    """Whether rotation about the y axis leaves the object unchanged for evaluation.

    Bottle, bowl and can always are; a mug is when its handle is not visible (the public
    ``handle_visibility == 0``), because then no view can tell its yaw.
    """
    return int(class_id) in SYMMETRIC_CLASS_IDS or (int(class_id) == MUG and not handle_visible)
