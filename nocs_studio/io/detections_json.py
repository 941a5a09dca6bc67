"""Per-frame detections as JSON a user can read (``nocs-studio predict``'s ``OUT/detections/``).

One file per frame, ``<frame id>.json``::

    {"format": "nocs-studio-detections", "version": 1,
     "frame": "000012", "image": "/data/scan/color/000012.png", "width": 640, "height": 480,
     "intrinsics": {"fx": .., "fy": .., "cx": .., "cy": ..},
     "model": "/path/to/checkpoint.pt", "method": "nocs",
     "detections": [
       {"class": "mug", "class_id": 6, "score": 0.93,
        "box_xyxy": [x1, y1, x2, y2],                       # pixels, float
        "mask": {"size": [480, 640], "counts": [..]},       # COCO run-length encoding (uncompressed)
        "mask_pixels": 5120,
        "fit": {"ok": true, "reason": "", "points": 4810, "inlier_ratio": 0.93, "rms_residual_m": 0.004},
        "pose": {"rotation": [[..], [..], [..]], "translation_m": [x, y, z], "scale_m": 0.21,
                 "extents_nocs": [..], "RT": [[..] x 4]},    # null when the fit failed
        "size_m": [w, h, d]}]}                               # null when the fit failed

The mask uses COCO's uncompressed RLE (column-major run lengths starting with a background run),
which ``pycocotools.mask.frPyObjects`` reads; ``decode_rle`` here is its inverse of
``encode_rle``. ``RT`` is the public 4x4 convention (``[[s R, t], [0, 0, 0, 1]]``), ``size_m``
the metric box (``scale_m * extents_nocs``).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..categories import CLASS_NAMES
from ..detection import Detection
from ..errors import DataError
from ..geometry import Intrinsics
from .atomic import atomic_write_text
from .text import read_json_document

FORMAT = "nocs-studio-detections"
VERSION = 1


def encode_rle(mask: np.ndarray) -> dict:
    """COCO's uncompressed RLE of a 2D bool mask: ``{"size": [h, w], "counts": [...]}``."""
    mask = np.asarray(mask, dtype=bool)
    flat = mask.ravel(order="F").astype(np.int8)
    changes = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate([[0], changes, [flat.size]])
    counts = np.diff(bounds).tolist()
    if flat.size and flat[0]:  # COCO's first run counts background pixels
        counts = [0, *counts]
    return {"size": [int(mask.shape[0]), int(mask.shape[1])], "counts": [int(c) for c in counts]}


def decode_rle(rle: dict) -> np.ndarray:
    """The bool mask of ``encode_rle``'s output (uncompressed COCO RLE)."""
    height, width = (int(v) for v in rle["size"])
    counts = np.asarray(rle["counts"], dtype=np.int64)
    if counts.sum() != height * width or np.any(counts < 0):
        raise ValueError(f"run lengths sum to {int(counts.sum())}, expected {height * width}")
    values = np.arange(len(counts)) % 2 == 1
    return np.repeat(values, counts).reshape((height, width), order="F")


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def detection_to_json(detection: Detection) -> dict:
    """One detection as a JSON-ready dict (see the module docstring)."""
    fit = detection.fit
    pose = detection.pose
    mask = detection.mask
    out = {
        "class": CLASS_NAMES[detection.class_id],
        "class_id": int(detection.class_id),
        "score": round(float(detection.score), 6),
        "box_xyxy": [round(float(v), 2) for v in np.asarray(detection.box_xyxy)],
        "mask": encode_rle(mask),
        "mask_pixels": int(mask.sum()),
        "fit": {"ok": bool(fit.ok), "reason": fit.reason, "points": int(fit.num_points),
                "inlier_ratio": round(float(fit.inlier_ratio), 4),
                "rms_residual_m": _finite_or_none(round(float(fit.rms_residual_m), 6))},
        "pose": None,
        "size_m": None,
    }
    if pose is not None:
        out["pose"] = {
            "rotation": np.round(pose.rotation, 6).tolist(),
            "translation_m": np.round(pose.translation, 6).tolist(),
            "scale_m": round(float(pose.scale), 6),
            "extents_nocs": np.round(pose.extents, 6).tolist(),
            "RT": np.round(pose.rt, 6).tolist(),
        }
        out["size_m"] = np.round(pose.size_m, 6).tolist()
    return out


def frame_detections_json(
    detections: Sequence[Detection],
    *,
    frame_id: str,
    image: str | os.PathLike,
    intrinsics: Intrinsics,
    model: str | os.PathLike | None,
    method: str,
) -> dict:
    """The whole file of one frame (see the module docstring)."""
    return {
        "format": FORMAT,
        "version": VERSION,
        "frame": frame_id,
        "image": os.fspath(image),
        "width": int(intrinsics.width),
        "height": int(intrinsics.height),
        "intrinsics": {"fx": intrinsics.fx, "fy": intrinsics.fy, "cx": intrinsics.cx, "cy": intrinsics.cy},
        "model": None if model is None else os.fspath(model),
        "method": method,
        "detections": [detection_to_json(d) for d in sorted(detections, key=lambda d: -float(d.score))],
    }


def write_frame_detections(path: str | os.PathLike, document: dict) -> None:
    """Write one frame's JSON atomically."""
    atomic_write_text(path, json.dumps(document, indent=1) + "\n")


def read_frame_detections(path: str | os.PathLike) -> dict:
    """Read one frame's JSON, checking its format marker; masks stay RLE (``decode_rle``).

    Raises:
        DataError: unreadable, not JSON, or not a detections file of this format.
    """
    path = Path(path)
    document = read_json_document(path, format_name=FORMAT)
    if document.get("version") != VERSION:
        raise DataError(path, f"version {document.get('version')!r} is not supported (expected {VERSION})")
    return document
