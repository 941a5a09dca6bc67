"""``ModelPredictions``: detections from a NOCS R-CNN checkpoint, run in a background thread, cached per frame.

``predict(index, frame)`` never runs the network: it returns the frame's cached detections, or
queues the frame and returns a ``pending`` ``FramePredictions``; one worker thread loads the
checkpoint and works through the queue (the frame in ``focus`` first), and ``on_ready`` callbacks
say when a frame's detections are there. A checkpoint that does not load leaves the source in an
error state (``error``) instead of raising, so the viewer keeps serving the frames.

Detections are cached cropped to their mask's box (NOCS as float16), per checkpoint, so that
switching back to a checkpoint shows its frames at once and a long sequence stays small.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nocs_studio.categories import CLASS_NAMES
from nocs_studio.errors import DataError
from nocs_studio.frames import Frame

from .predictions import FramePredictions, PredictedObject

CHECKPOINT_SUFFIXES = (".pt", ".pth", ".ckpt")


def find_checkpoints(checkpoint: str | Path) -> list[Path]:
    """Checkpoints to offer: ``checkpoint``, the files next to it and those in a ``models`` folder there."""
    checkpoint = Path(checkpoint)
    found = {checkpoint.resolve()}
    for folder in (checkpoint.parent, checkpoint.parent / "models"):
        if folder.is_dir():
            found.update(p.resolve() for p in folder.iterdir() if p.suffix in CHECKPOINT_SUFFIXES and p.is_file())
    return sorted(found)


@dataclass(frozen=True)
class _CroppedDetection:
    """A posed detection with its mask and NOCS map on a window of the image (top-left at ``offset``)."""

    class_id: int
    score: float
    rt: np.ndarray
    extents: np.ndarray
    offset: tuple[int, int]
    mask: np.ndarray
    nocs: np.ndarray
    inlier_ratio: float
    inlier_pixels: np.ndarray

    @classmethod
    def of(cls, detection) -> _CroppedDetection:
        crop = detection.crop  # the pipeline's window: the full-image maps are never built
        pose = detection.pose
        return cls(int(detection.class_id), float(detection.score), pose.rt, pose.extents, tuple(crop.offset),
                   np.asarray(crop.mask, dtype=bool).copy(), np.asarray(crop.nocs, dtype=np.float16),
                   float(detection.fit.inlier_ratio), np.asarray(detection.fit.inlier_pixels))

    def expand(self, shape: tuple[int, int]) -> PredictedObject:
        mask = np.zeros(shape, dtype=bool)
        nocs = np.zeros((*shape, 3), dtype=np.float16)
        (y0, x0), (h, w) = self.offset, self.mask.shape
        mask[y0:y0 + h, x0:x0 + w] = self.mask
        nocs[y0:y0 + h, x0:x0 + w] = self.nocs
        return PredictedObject(self.class_id, self.score, self.rt, self.extents, mask=mask, nocs=nocs,
                               inlier_ratio=self.inlier_ratio, inlier_pixels=self.inlier_pixels)


@dataclass(frozen=True)
class _FrameDetections:
    shape: tuple[int, int]
    objects: tuple[_CroppedDetection, ...]
    unposed: tuple[str, ...]


@dataclass(frozen=True)
class ModelState:
    """What the model source is doing, for the UI.

    Attributes:
        checkpoint: the checkpoint in use.
        loaded: the network is loaded.
        error: why the checkpoint does not load (one line), or None.
        done: frames with detections cached for this checkpoint.
        queued: frames waiting for the network.
        running: the frame being computed, or None.
        last_frame_s: seconds the last frame took (network and fits).
    """

    checkpoint: Path
    loaded: bool
    error: str | None
    done: int
    queued: int
    running: int | None
    last_frame_s: float


class ModelPredictions:
    """Detections of a checkpoint, computed by one background thread and cached per frame.

    Args:
        checkpoint: the checkpoint file (``nocs_studio.model.save_checkpoint``).
        device: torch device for the network (``"auto"``: CUDA when available).
        max_detections: most detections kept per frame (highest scores first).
        max_queued: most frames waiting; the oldest requests are dropped past it (asked again
            when their frame is shown again), so playback does not build a backlog.
        load: ``load(checkpoint, device=, max_detections=)`` -> a predictor (default
            ``nocs_studio.pipeline.Predictor.load``: the network's heads and the fitter then run
            on the kept detections only).
    """

    def __init__(self, checkpoint: str | Path, *, device: str = "auto", max_detections: int = 10,
                 max_queued: int = 8, load: Callable | None = None):
        self.checkpoint = Path(checkpoint).resolve()
        self.device = device
        self.max_detections = max_detections
        self.max_queued = max_queued
        self._load = load
        self._predictor = None
        self._error: str | None = None
        self._loaded_checkpoint: Path | None = None
        self._cache: dict[Path, dict[int, _FrameDetections]] = {}
        self._queue: dict[int, Frame] = {}  # insertion order = request order
        self._focus: int | None = None
        self._running: int | None = None
        self._last_frame_s = 0.0
        self._ready_callbacks: list[Callable[[int], None]] = []
        self._state_callbacks: list[Callable[[ModelState], None]] = []
        self._wake = threading.Condition()
        self._stopped = False
        self._thread = threading.Thread(target=self._work, name="viewer-model", daemon=True)
        self._thread.start()

    @property
    def name(self) -> str:
        return f"model `{self.checkpoint.name}`"

    @property
    def error(self) -> str | None:
        """Why the current checkpoint does not load, or None."""
        with self._wake:
            return self._error if self._loaded_checkpoint == self.checkpoint else None

    def on_ready(self, callback: Callable[[int], None]) -> Callable[[int], None]:
        """Decorator: ``callback(index)`` (worker thread) once frame ``index``'s detections are cached."""
        self._ready_callbacks.append(callback)
        return callback

    def on_state(self, callback: Callable[[ModelState], None]) -> Callable[[ModelState], None]:
        """Decorator: ``callback(state)`` now and (worker thread) when loading, the queue or an error changes.

        Called at once too, so that a checkpoint that failed before the callback was added is told.
        """
        self._state_callbacks.append(callback)
        callback(self.state())
        return callback

    def state(self) -> ModelState:
        with self._wake:
            return self._state_locked()

    def _state_locked(self) -> ModelState:
        current = self._loaded_checkpoint == self.checkpoint
        return ModelState(self.checkpoint, current and self._predictor is not None,
                          self._error if current else None, len(self._cache.get(self.checkpoint, {})),
                          len(self._queue), self._running, self._last_frame_s)

    def focus(self, index: int) -> None:
        """Compute frame ``index`` next when it is queued (the frame on screen)."""
        with self._wake:
            self._focus = index

    def predict(self, index: int, frame: Frame) -> FramePredictions | None:
        """The cached detections of frame ``index``; otherwise queue it and say ``pending``.

        Returns None (no detections to show) while the checkpoint does not load.
        """
        with self._wake:
            cached = self._cache.get(self.checkpoint, {}).get(index)
            if cached is not None:
                return FramePredictions(tuple(o.expand(cached.shape) for o in cached.objects),
                                        unposed=cached.unposed)
            if self.error is not None:
                return None
            self._queue.pop(index, None)
            self._queue[index] = frame
            while len(self._queue) > self.max_queued:
                self._queue.pop(next(iter(self._queue)))
            self._wake.notify_all()
            state = self._state_locked()
        self._emit(state)
        return FramePredictions((), pending=True)

    def set_checkpoint(self, checkpoint: str | Path) -> None:
        """Use another checkpoint (loaded in the background; its cached frames show at once)."""
        with self._wake:
            self.checkpoint = Path(checkpoint).resolve()
            self._queue.clear()
            self._wake.notify_all()
            state = self._state_locked()
        self._emit(state)

    def wait_idle(self, timeout_s: float = 60.0) -> bool:
        """Block until the checkpoint is loaded (or failed) and the queue is empty (tests, scripts)."""
        deadline = time.monotonic() + timeout_s
        with self._wake:
            while not (self._loaded_checkpoint == self.checkpoint and not self._queue and self._running is None):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._wake.wait(left)
            return True

    def close(self) -> None:
        """Stop the worker (the frame being computed finishes first)."""
        with self._wake:
            self._stopped = True
            self._queue.clear()
            self._wake.notify_all()
        self._thread.join(timeout=30)

    def _emit(self, state: ModelState) -> None:
        for callback in self._state_callbacks:
            callback(state)

    def _next_job(self) -> int | None:
        if self._focus in self._queue:
            return self._focus
        return next(iter(self._queue), None)

    def _work(self) -> None:
        while True:
            with self._wake:
                self._wake.wait_for(lambda: self._stopped or self._loaded_checkpoint != self.checkpoint
                                    or (self._queue and self._error is None))
                if self._stopped:
                    return
                checkpoint = self.checkpoint
                needs_load = self._loaded_checkpoint != checkpoint
                index = None if needs_load else self._next_job()
                frame = None if index is None else self._queue.pop(index)
                self._running = index
            if needs_load:
                self._load_checkpoint(checkpoint)
                continue
            start = time.perf_counter()
            try:
                detections = self._predictor.predict(frame.rgb, frame.depth_m, frame.intrinsics)
                result = self._crop(frame, detections)
            except Exception as exc:  # noqa: BLE001 - a frame the network cannot take shows why
                result = _FrameDetections(frame.depth_m.shape, (), (f"the model failed on this frame: {exc}",))
            with self._wake:
                self._last_frame_s = time.perf_counter() - start
                current = checkpoint == self.checkpoint  # not switched meanwhile
                if current:
                    self._cache.setdefault(checkpoint, {})[index] = result
            if current:  # still "running" while the viewer takes the frame, so wait_idle covers it
                for callback in self._ready_callbacks:
                    callback(index)
            with self._wake:
                self._running = None
                self._wake.notify_all()
                state = self._state_locked()
            self._emit(state)

    def _load_checkpoint(self, checkpoint: Path) -> None:
        self._emit(self.state())
        try:
            load = self._load
            if load is None:
                from nocs_studio.pipeline import Predictor

                load = Predictor.load
            predictor, error = load(checkpoint, device=self.device, max_detections=self.max_detections), None
        except Exception as exc:  # noqa: BLE001 - any failure to load is a message, not a crash
            # A DataError names the file already; anything else gets the file named here.
            detail = str(exc) if isinstance(exc, DataError) else f"{checkpoint}: {exc}"
            predictor, error = None, f"checkpoint does not load: {detail}"
        with self._wake:
            self._loaded_checkpoint, self._predictor, self._error = checkpoint, predictor, error
            self._running = None
            if error is not None:
                self._queue.clear()
            self._wake.notify_all()
            state = self._state_locked()
        self._emit(state)

    def _crop(self, frame: Frame, detections) -> _FrameDetections:
        detections = sorted(detections, key=lambda d: -d.score)[: self.max_detections]
        posed = tuple(_CroppedDetection.of(d) for d in detections if d.pose is not None)
        unposed = tuple(f"{CLASS_NAMES[d.class_id]} {d.score:.2f}: {d.fit.reason}"
                        for d in detections if d.pose is None)
        return _FrameDetections(frame.depth_m.shape, posed, unposed)
