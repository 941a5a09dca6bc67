"""2D box labels of an RGB-D folder (``boxes.json``): the ground truth ``predict`` scores real frames on.

Real captures rarely come with poses; boxes are quick to draw and say whether a detector finds the
objects and stays quiet on background. The file lies in the RGB-D folder beside ``intrinsics.json``::

    {"format": "nocs-studio-boxes-2d",
     "frames": {"000000": [{"class": "mug", "box_xyxy": [412, 188, 470, 251]},
                           {"class": "bowl", "box_xyxy": [101, 230, 220, 300]}],
                "000001": []}}

A frame listed with an empty list is labelled and holds none of the six classes (a negative
frame); frames not listed are unlabelled and are not scored. Boxes are pixels (x1, y1, x2, y2)
with x2 > x1 and y2 > y1; classes are names or ids 1..6.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..categories import CLASS_IDS, CLASS_NAMES
from ..errors import DataError
from .text import read_json_document

BOXES_NAME = "boxes.json"
FORMAT = "nocs-studio-boxes-2d"


def _class_id(path: Path, frame: str, value) -> int:
    if isinstance(value, str) and value in CLASS_IDS and CLASS_IDS[value] > 0:
        return CLASS_IDS[value]
    if isinstance(value, int) and not isinstance(value, bool) and 1 <= value < len(CLASS_NAMES):
        return value
    raise DataError(path, f"unknown class {value!r} (expected one of {', '.join(CLASS_NAMES[1:])})",
                    field=f"frames.{frame}")


def read_boxes_2d(path: str | os.PathLike) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{frame id: (class ids (G,), boxes (G, 4) float x1, y1, x2, y2)}`` of a ``boxes.json``.

    Raises:
        DataError: unreadable file, wrong format marker, an unknown class or a bad box (named).
    """
    path = Path(path)
    document = read_json_document(path, format_name=FORMAT)
    frames = document.get("frames")
    if not isinstance(frames, dict):
        raise DataError(path, "expected an object of frame id -> list of boxes", field="frames")
    labels = {}
    for frame, objects in frames.items():
        if not isinstance(objects, list):
            raise DataError(path, "expected a list of boxes", field=f"frames.{frame}")
        class_ids, boxes = [], []
        for obj in objects:
            box = obj.get("box_xyxy") if isinstance(obj, dict) else None
            try:
                values = np.asarray(box, dtype=np.float64).reshape(4)
            except (TypeError, ValueError):
                raise DataError(path, f"expected box_xyxy of 4 numbers, got {box!r}", field=f"frames.{frame}") from None
            if not np.all(np.isfinite(values)) or values[2] <= values[0] or values[3] <= values[1]:
                raise DataError(path, f"box {values.tolist()} is not x1 < x2, y1 < y2", field=f"frames.{frame}")
            class_ids.append(_class_id(path, frame, obj.get("class")))
            boxes.append(values)
        labels[str(frame)] = (np.array(class_ids, np.int64), np.array(boxes, np.float64).reshape(-1, 4))
    return labels


def boxes_2d_document(labels: dict[str, list[tuple[str | int, list[float]]]]) -> dict:
    """The ``boxes.json`` document of ``{frame id: [(class, [x1, y1, x2, y2]), ...]}``."""
    return {"format": FORMAT, "frames": {
        frame: [{"class": CLASS_NAMES[c] if isinstance(c, int) else c, "box_xyxy": [float(v) for v in box]}
                for c, box in objects]
        for frame, objects in labels.items()}}
