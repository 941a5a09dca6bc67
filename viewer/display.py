"""What the controls ask to see, and the detections and GT boxes that pass it."""

from __future__ import annotations

from dataclasses import dataclass, field

from nocs_studio.categories import OBJECT_CLASS_IDS

from .frame_cache import PreparedFrame

LAYERS = ("points", "NOCS colours", "detections", "ground truth", "labels", "NOCS shape", "fit inliers",
          "frustum", "trajectory")
"""Layer toggles of the 3D scene ("NOCS shape" and "fit inliers" need detections with NOCS maps)."""
LAYERS_OFF_AT_START = frozenset({"NOCS colours", "fit inliers"})
DEFAULT_SCORE_THRESHOLD = 0.5
"""Detections scoring less are hidden at start: below it a trained model's boxes are mostly
duplicates and misses that crowd the confident ones."""


@dataclass(frozen=True)
class DisplayOptions:
    """The controls' state that decides what is drawn.

    Attributes:
        score_threshold: detections below it are hidden.
        classes: class ids shown (detections and GT).
        layers: names from ``LAYERS`` that are on.
        selected: index of the selected detection (highlighted), or None.
        iou_method: the 3D IoU of the object table (``nocs_studio.evaluate.IOU_METHODS``).
    """

    score_threshold: float = DEFAULT_SCORE_THRESHOLD
    classes: frozenset[int] = frozenset(OBJECT_CLASS_IDS)
    layers: frozenset[str] = field(default_factory=lambda: frozenset(LAYERS) - LAYERS_OFF_AT_START)
    selected: int | None = None
    iou_method: str = "exact"


def shown_detections(prepared: PreparedFrame, options: DisplayOptions) -> list[int]:
    """Indices of the frame's detections that pass the score threshold and the class filter."""
    if prepared.predictions is None:
        return []
    return [i for i, o in enumerate(prepared.predictions.objects)
            if o.score >= options.score_threshold and o.class_id in options.classes]


def shown_ground_truth(prepared: PreparedFrame, options: DisplayOptions) -> list[int]:
    """Indices of the frame's GT boxes of the shown classes."""
    if prepared.gt is None:
        return []
    return [j for j, c in enumerate(prepared.gt.class_ids) if int(c) in options.classes]
