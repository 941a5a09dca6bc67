"""Decoded frames ready to show (downsampled cloud, 2D panel bases, predictions), in a bounded LRU cache.

Preparing a frame decodes its PNGs, back-projects and downsamples its cloud and draws the panel
images that do not depend on the controls; everything that does (score threshold, class filter,
selection) is applied on top at display time, so a cached frame shows without decoding again.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace

import cv2
import numpy as np

from nocs_studio.categories import CLASS_COLORS
from nocs_studio.errors import DataError
from nocs_studio.frames import Frame
from nocs_studio.geometry import Intrinsics, backproject
from nocs_studio.io.gt_pickles import FrameGroundTruth
from nocs_studio.overlays import depth_to_rgb, nocs_to_rgb

from .object_clouds import ObjectCloud, object_cloud
from .object_rows import ObjectRow, frame_ground_truth, object_rows
from .predictions import FramePredictions, PredictionSource
from nocs_studio.io.sources import FrameSource


@dataclass(frozen=True)
class PreparedFrame:
    """A frame's data in the form the panels show.

    Attributes:
        index: frame index in the source.
        frame_id: its name.
        error: why the frame cannot be shown (one line), or None.
        frame: the decoded frame (None when unreadable).
        points: (N, 3) float32 camera-frame cloud, at most the point budget.
        colors: (N, 3) uint8 colours of ``points``.
        nocs_colors: the same with object points in their NOCS colour (None without NOCS maps).
        predictions: the frame's detections (None: the source has none for it).
        gt: the GT boxes (results pickle's, else the labels' poses), or None.
        rows: per-object table rows (detections matched to ``gt``).
        panel_intrinsics: the camera of the panel images.
        rgb: (h, w, 3) panel-size colour image.
        depth_rgb: panel-size depth colour map.
        mask_rgb: panel-size GT instance masks in class colours (None without labels).
        gt_nocs_rgb: panel-size GT NOCS map (None without coord labels).
        pred_nocs_rgb: panel-size predicted NOCS map (None when the detections carry none).
        cloud_pixels: (rows, cols) of ``points`` in the image.
        object_clouds: per detection, its observed points (fit inliers / outliers) and predicted
            NOCS shape (None for a detection without mask and NOCS map).
    """

    index: int
    frame_id: str
    error: str | None = None
    frame: Frame | None = None
    points: np.ndarray | None = None
    colors: np.ndarray | None = None
    nocs_colors: np.ndarray | None = None
    predictions: FramePredictions | None = None
    gt: FrameGroundTruth | None = None
    rows: tuple[ObjectRow, ...] = ()
    panel_intrinsics: Intrinsics | None = None
    rgb: np.ndarray | None = None
    depth_rgb: np.ndarray | None = None
    mask_rgb: np.ndarray | None = None
    gt_nocs_rgb: np.ndarray | None = None
    pred_nocs_rgb: np.ndarray | None = None
    cloud_pixels: tuple[np.ndarray, np.ndarray] | None = None
    object_clouds: tuple[ObjectCloud | None, ...] = ()


def downsample_cloud(frame: Frame, *, point_budget: int) -> tuple[np.ndarray, np.ndarray, tuple]:
    """The frame's back-projected points (float32), colours and pixels: every k-th valid pixel within budget."""
    points, (rows, cols) = backproject(frame.depth_m, frame.intrinsics)
    step = max(1, -(-len(points) // point_budget))  # ceil: never more than the budget
    rows, cols = rows[::step], cols[::step]
    return points[::step].astype(np.float32), frame.rgb[rows, cols], (rows, cols)


def nocs_point_colors(
    frame: Frame, predictions: FramePredictions | None, colors: np.ndarray, pixels: tuple
) -> np.ndarray | None:
    """The cloud's colours with object points in their NOCS colour: predicted NOCS where a detection
    carries a map, else the GT NOCS; None when the frame has neither."""
    rows, cols = pixels
    out = colors.copy()
    found = False
    if frame.gt is not None:
        for inst in frame.gt.objects():
            if inst.nocs is None:
                continue
            inside = inst.mask[rows, cols]
            out[inside] = nocs_to_rgb(inst.nocs[rows[inside], cols[inside]])
            found = True
    for obj in sorted((o for o in (predictions.objects if predictions else ()) if o.nocs is not None
                       and o.mask is not None), key=lambda o: o.score):
        inside = obj.mask[rows, cols]
        out[inside] = nocs_to_rgb(obj.nocs[rows[inside], cols[inside]])
        found = True
    return out if found else None


def _resize(image: np.ndarray, size: tuple[int, int], *, nearest: bool) -> np.ndarray:
    if image.shape[1] == size[0] and image.shape[0] == size[1]:
        return image
    smooth = cv2.INTER_AREA if size[0] < image.shape[1] else cv2.INTER_LINEAR  # area: shrinking without aliasing
    return cv2.resize(image, size, interpolation=cv2.INTER_NEAREST if nearest else smooth)


def _label_images(frame: Frame, size: tuple[int, int]) -> tuple[np.ndarray | None, np.ndarray | None]:
    if frame.gt is None:
        return None, None
    objects = frame.gt.objects()
    mask_rgb = np.zeros(frame.rgb.shape, dtype=np.uint8)
    union = np.zeros(frame.rgb.shape[:2], dtype=bool)
    for inst in objects:
        mask_rgb[inst.mask] = CLASS_COLORS.get(inst.class_id, (200, 200, 200))
        union |= inst.mask
    nocs_map = next((inst.nocs for inst in objects if inst.nocs is not None), None)
    gt_nocs = nocs_to_rgb(nocs_map, union) if nocs_map is not None else None
    return (_resize(mask_rgb, size, nearest=True),
            _resize(gt_nocs, size, nearest=True) if gt_nocs is not None else None)


def _pred_nocs_image(frame: Frame, predictions: FramePredictions | None, size) -> np.ndarray | None:
    with_nocs = [o for o in (predictions.objects if predictions else ()) if o.nocs is not None and o.mask is not None]
    if not with_nocs:
        return None
    image = np.zeros(frame.rgb.shape, dtype=np.uint8)
    for obj in sorted(with_nocs, key=lambda o: o.score):  # the best detection ends on top
        image[obj.mask] = nocs_to_rgb(obj.nocs)[obj.mask]
    return _resize(image, size, nearest=True)


def prepare_frame(
    source: FrameSource,
    predictions: PredictionSource | None,
    index: int,
    *,
    point_budget: int,
    panel_width: int,
) -> PreparedFrame:
    """Load and prepare frame ``index``; an unreadable frame gives a ``PreparedFrame`` with ``error``."""
    frame_id = source.frame_ids[index]
    try:
        frame = source.load(index)
        found = predictions.predict(index, frame) if predictions is not None else None
    except DataError as exc:
        return PreparedFrame(index, frame_id, error=str(exc))
    points, colors, pixels = downsample_cloud(frame, point_budget=point_budget)
    # Every frame's panels take the panel's width, so the 2D view looks the same whatever the frame size.
    factor = panel_width / frame.intrinsics.width
    panel_k = frame.intrinsics.scaled(factor) if factor != 1.0 else frame.intrinsics
    size = (panel_k.width, panel_k.height)
    mask_rgb, gt_nocs_rgb = _label_images(frame, size)
    prepared = PreparedFrame(
        index, frame_id, frame=frame, points=points, colors=colors, panel_intrinsics=panel_k,
        rgb=_resize(frame.rgb, size, nearest=False),
        depth_rgb=_resize(depth_to_rgb(frame.depth_m), size, nearest=True),
        mask_rgb=mask_rgb, gt_nocs_rgb=gt_nocs_rgb, cloud_pixels=pixels,
    )
    return with_predictions(prepared, found)


def with_predictions(prepared: PreparedFrame, found: FramePredictions | None) -> PreparedFrame:
    """``prepared`` (a readable frame) with ``found`` as its detections and what depends on them."""
    frame = prepared.frame
    gt = frame_ground_truth(frame, found)
    size = (prepared.panel_intrinsics.width, prepared.panel_intrinsics.height)
    return replace(
        prepared,
        predictions=found, gt=gt,
        nocs_colors=nocs_point_colors(frame, found, prepared.colors, prepared.cloud_pixels),
        rows=tuple(object_rows(found.objects, gt)) if found is not None else (),
        pred_nocs_rgb=_pred_nocs_image(frame, found, size),
        object_clouds=tuple(object_cloud(frame, o) for o in found.objects) if found is not None else (),
    )


class FrameCache:
    """Prepared frames, least recently used dropped past ``max_frames``; safe to call from threads.

    ``prefetch`` prepares frames in one background thread (the frames after the one shown, so
    that playback rarely waits); a ``get`` of a frame being prefetched waits for that work
    instead of repeating it.

    Args:
        source: the frames.
        predictions: the detections, or None.
        max_frames: how many prepared frames to keep (a 640x480 frame is about 3 MB).
        point_budget: most points of a frame's cloud.
        panel_width: width of the 2D panel images (frames are resized to it).
    """

    def __init__(
        self,
        source: FrameSource,
        predictions: PredictionSource | None,
        *,
        max_frames: int = 32,
        point_budget: int = 60_000,
        panel_width: int = 320,
    ):
        self.source = source
        self.predictions = predictions
        self.max_frames = max_frames
        self.point_budget = point_budget
        self.panel_width = panel_width
        self.prepared_count = 0
        self._frames: OrderedDict[int, PreparedFrame] = OrderedDict()
        self._pending: dict[int, Future] = {}
        self._lock = threading.Lock()
        self._executor: ThreadPoolExecutor | None = None

    def __contains__(self, index: int) -> bool:
        with self._lock:
            return index in self._frames

    def __len__(self) -> int:
        with self._lock:
            return len(self._frames)

    def _prepare(self, index: int) -> PreparedFrame:
        prepared = prepare_frame(self.source, self.predictions, index,
                                 point_budget=self.point_budget, panel_width=self.panel_width)
        with self._lock:
            self.prepared_count += 1
            self._frames[index] = prepared
            self._frames.move_to_end(index)
            while len(self._frames) > self.max_frames:
                self._frames.popitem(last=False)
            self._pending.pop(index, None)
        return prepared

    def get(self, index: int) -> PreparedFrame:
        """Frame ``index`` prepared (from the cache when there).

        A cached frame whose detections were ``pending`` asks the prediction source again, and
        takes them on without decoding the frame again once they are there.
        """
        with self._lock:
            cached = self._frames.get(index)
            if cached is not None:
                self._frames.move_to_end(index)
            pending = self._pending.get(index)
        if cached is None:
            return pending.result() if pending is not None else self._prepare(index)
        if cached.predictions is None or not cached.predictions.pending:
            return cached
        found = self.predictions.predict(index, cached.frame)
        if found is not None and found.pending:
            return cached
        updated = with_predictions(cached, found)
        with self._lock:
            if index in self._frames:
                self._frames[index] = updated
        return updated

    def clear(self) -> None:
        """Forget every prepared frame (the prediction source changed)."""
        with self._lock:
            self._frames.clear()

    def prefetch(self, indices: list[int]) -> None:
        """Prepare ``indices`` in the background, in order, skipping cached and pending ones."""
        with self._lock:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="viewer-prefetch")
            for index in indices[: self.max_frames - 1]:  # never evict what is about to be shown
                if index not in self._frames and index not in self._pending:
                    self._pending[index] = self._executor.submit(self._prepare, index)

    def close(self) -> None:
        """Stop the prefetch thread (pending work is dropped)."""
        with self._lock:
            executor, self._executor = self._executor, None
        if executor is not None:
            executor.shutdown(wait=False, cancel_futures=True)
