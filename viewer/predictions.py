"""Prediction sources: what the viewer shows as detections for a frame.

A prediction source has ``name`` and ``predict(index, frame) -> FramePredictions | None`` (None:
nothing for this frame; ``pending``: not computed yet, ask again). ``ResultsPredictions`` reads
results pickles; ``viewer.model_predictions.ModelPredictions`` (``--model``) runs a checkpoint in
the background.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from nocs_studio.errors import DataError
from nocs_studio.frames import Frame
from nocs_studio.io.gt_pickles import FrameGroundTruth
from nocs_studio.io.results import ImageResult


@dataclass(frozen=True)
class PredictedObject:
    """One detection to show.

    Attributes:
        class_id: NOCS class id.
        score: detection score in [0, 1].
        rt: (4, 4) pose [[s R, t], [0, 0, 0, 1]].
        extents: (3,) NOCS box extents.
        mask: (H, W) bool instance mask, when the source has one.
        nocs: (H, W, 3) predicted NOCS map (valid inside ``mask``), when the source has one.
        inlier_ratio: fraction of the mask's depth points the pose fit kept (NaN: no fit known).
        inlier_pixels: (K, 2) int (row, col) of the fit's inliers, when known.
    """

    class_id: int
    score: float
    rt: np.ndarray
    extents: np.ndarray
    mask: np.ndarray | None = None
    nocs: np.ndarray | None = None
    inlier_ratio: float = float("nan")
    inlier_pixels: np.ndarray | None = None


@dataclass(frozen=True)
class FramePredictions:
    """A frame's detections and, when the source carries it (results pickles do), its ground truth.

    Attributes:
        objects: the detections with a pose.
        gt: the ground truth the source carries, or None.
        pending: the source is still computing this frame's detections (``objects`` is empty):
            ask again later (a model source computes in the background).
        unposed: reasons of the detections whose pose fit failed (not in ``objects``).
    """

    objects: tuple[PredictedObject, ...]
    gt: FrameGroundTruth | None = None
    pending: bool = False
    unposed: tuple[str, ...] = ()


class PredictionSource(Protocol):
    """Where detections come from (results pickles now, a model next)."""

    name: str

    def predict(self, index: int, frame: Frame) -> FramePredictions | None: ...


def _path_parts(text: str) -> tuple[str, ...]:
    """Path components of an image path or frame id, without a ``_color.png``-style suffix."""
    parts = [p for p in str(text).replace("\\", "/").split("/") if p and p != "."]
    if parts:
        last = parts[-1]
        for suffix in ("_color.png", "_color.jpg", ".png", ".jpg"):
            last = last.removesuffix(suffix)
        parts[-1] = last
    return tuple(parts)


def match_results_to_frames(results: list[ImageResult], frame_ids: list[str]) -> dict[int, ImageResult]:
    """Frame index -> result, matching each result's ``image_path`` to a frame id by path suffix.

    A result matches the frame whose id shares the longest run of trailing path components with
    its ``image_path`` (``data/real/test/scene_1/0000`` matches ``scene_1/0000``), if that frame is
    the only one with that run and the run covers the frame id or at least two components.
    """
    frames = [_path_parts(f) for f in frame_ids]
    by_suffix: dict[tuple[str, ...], list[int]] = {}
    for index, parts in enumerate(frames):
        for length in range(1, len(parts) + 1):
            by_suffix.setdefault(parts[-length:], []).append(index)
    matched: dict[int, ImageResult] = {}
    for result in results:
        parts = _path_parts(result.image_path)
        best = None
        for length in range(len(parts), 0, -1):
            candidates = by_suffix.get(parts[-length:])
            if candidates:
                if len(candidates) == 1 and (length >= 2 or length == len(frames[candidates[0]])):
                    best = candidates[0]
                break
        if best is not None:
            matched[best] = result
    return matched


def _gt_of(result: ImageResult) -> FrameGroundTruth | None:
    if len(result.gt_class_ids) == 0:
        return None
    return FrameGroundTruth(
        class_ids=result.gt_class_ids, rts=result.gt_rts, scales=result.gt_scales,
        handle_visibility=result.gt_handle_visibility, bboxes=result.gt_bboxes,
        image_path=result.image_path, source=result.source)


class ResultsPredictions:
    """Detections from a folder of ``results_*.pkl`` (public format), matched to the frames by path.

    Args:
        results_dir: the folder.
        frame_ids: the frames' ids (``FrameSource.frame_ids``).

    Attributes:
        matched: frame index -> result.
        unmatched: how many results match no frame.

    Raises:
        DataError: an unreadable folder or file, or no result matching any frame.
    """

    def __init__(self, results_dir: str | Path, frame_ids: list[str]):
        from nocs_studio.io.results import load_results_dir

        self.name = f"results `{Path(results_dir).name}`"
        results = load_results_dir(results_dir)
        self.matched = match_results_to_frames(results, frame_ids)
        self.unmatched = len(results) - len(self.matched)
        if not self.matched:
            raise DataError(results_dir, f"none of the {len(results)} results' image_path (e.g. "
                            f"{results[0].image_path!r}) matches a frame (e.g. {frame_ids[0]!r})")

    def predict(self, index: int, frame: Frame) -> FramePredictions | None:
        result = self.matched.get(index)
        if result is None:
            return None
        objects = tuple(
            PredictedObject(int(c), float(s), np.asarray(rt), np.asarray(e))
            for c, s, rt, e in zip(result.pred_class_ids, result.pred_scores, result.pred_rts, result.pred_scales)
        )
        return FramePredictions(objects, _gt_of(result))
