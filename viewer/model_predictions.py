"""``ModelPredictions``: detections from a NOCS R-CNN checkpoint, run in a background thread, cached per frame.

``predict(index, frame)`` never runs the network: it returns the frame's cached detections, or
queues the frame and returns a ``pending`` ``FramePredictions``; one worker thread loads the
checkpoint and works through the queue (the frame in ``focus`` first), and ``on_ready`` callbacks
say when a frame's detections are there. Given the sequence (``run_ahead``), the worker also
computes the frames nobody asked for yet, from the focus onwards, so that playback finds them
ready and the viewer can show "k/N frames ready". A checkpoint that does not load leaves the
source in an error state (``error``) instead of raising, so the viewer keeps serving the frames.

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
        done: frames finished for this checkpoint (detections cached, or the frame is unreadable).
        queued: frames waiting for the network.
        running: the frame being computed, or None.
        last_frame_s: seconds the last frame took (network and fits).
        total: frames of the sequence given to ``run_ahead`` (None: only asked-for frames run).
    """

    checkpoint: Path
    loaded: bool
    error: str | None
    done: int
    queued: int
    running: int | None
    last_frame_s: float
    total: int | None = None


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
        self._running_checkpoint: Path | None = None
        self._load_frame: Callable[[int], Frame] | None = None
        self._total: int | None = None
        self._unreadable: set[int] = set()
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
        with self._wake:
            self._state_callbacks.append(callback)
            callback(self._state_locked())
        return callback

    def state(self) -> ModelState:
        with self._wake:
            return self._state_locked()

    def _state_locked(self) -> ModelState:
        current = self._loaded_checkpoint == self.checkpoint
        cached = self._cache.get(self.checkpoint, {})
        done = len(cached) + len(self._unreadable - cached.keys())
        return ModelState(self.checkpoint, current and self._predictor is not None,
                          self._error if current else None, done,
                          len(self._queue), self._running, self._last_frame_s, self._total)

    def run_ahead(self, load: Callable[[int], Frame], count: int) -> None:
        """Compute all ``count`` frames in the background, ``load(index)`` giving each (``FrameSource.load``).

        Asked-for frames still come first; the others follow from the focus onwards, wrapping
        around. A frame that ``load`` cannot read counts as done (there is nothing to detect).
        """
        with self._wake:
            self._load_frame, self._total = load, count
            self._wake.notify_all()
            self._emit(self._state_locked())

    def is_ready(self, index: int) -> bool:
        """Whether frame ``index`` needs no more waiting: its detections are cached, it is unreadable,
        or the checkpoint does not load."""
        with self._wake:
            return (index in self._cache.get(self.checkpoint, {}) or index in self._unreadable
                    or self.error is not None)

    def _ahead_job(self) -> int | None:
        """The next frame to compute unasked: the first not done from the focus onwards (None: all done)."""
        if self._total is None or self._error is not None:
            return None
        cached = self._cache.get(self.checkpoint, {})
        start = self._focus if self._focus is not None and 0 <= self._focus < self._total else 0
        for k in range(self._total):
            index = (start + k) % self._total
            if index not in cached and index not in self._unreadable:
                return index
        return None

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
            if index == self._running and self._running_checkpoint == self.checkpoint:
                return FramePredictions((), pending=True)  # being computed (e.g. run ahead): not twice
            self._queue.pop(index, None)
            self._queue[index] = frame
            while len(self._queue) > self.max_queued:
                self._queue.pop(next(iter(self._queue)))
            self._wake.notify_all()
            self._emit(self._state_locked())
        return FramePredictions((), pending=True)

    def set_checkpoint(self, checkpoint: str | Path) -> None:
        """Use another checkpoint (loaded in the background; its cached frames show at once)."""
        with self._wake:
            self.checkpoint = Path(checkpoint).resolve()
            self._queue.clear()
            self._wake.notify_all()
            self._emit(self._state_locked())

    def wait_idle(self, timeout_s: float = 60.0) -> bool:
        """Block until the checkpoint is loaded (or failed), the queue is empty and, with ``run_ahead``,
        every frame is done (tests, scripts)."""
        deadline = time.monotonic() + timeout_s
        with self._wake:
            while not (self._loaded_checkpoint == self.checkpoint and not self._queue and self._running is None
                       and self._ahead_job() is None):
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
        """Tell the state callbacks (called with the lock held, so that no older state overtakes a newer one)."""
        for callback in self._state_callbacks:
            callback(state)

    def _next_job(self) -> int | None:
        """The focus when asked for; else the asked-for frame coming soonest after it (in request order
        without a sequence); else the next frame nobody asked for (``run_ahead``)."""
        if self._focus in self._queue:
            return self._focus
        if self._queue:
            if self._total is None or self._focus is None:
                return next(iter(self._queue))
            return min(self._queue, key=lambda i: (i - self._focus) % self._total)
        return self._ahead_job()

    def _work(self) -> None:
        while True:
            with self._wake:
                self._wake.wait_for(lambda: self._stopped or self._loaded_checkpoint != self.checkpoint
                                    or (self._error is None and (self._queue or self._ahead_job() is not None)))
                if self._stopped:
                    return
                checkpoint = self.checkpoint
                needs_load = self._loaded_checkpoint != checkpoint
                index = None if needs_load else self._next_job()
                frame = None if index is None else self._queue.pop(index, None)
                load = self._load_frame
                self._running, self._running_checkpoint = index, checkpoint
            if needs_load:
                self._load_checkpoint(checkpoint)
                continue
            if frame is None:  # a frame nobody asked for yet: read it here
                try:
                    frame = load(index)
                except Exception:  # noqa: BLE001 - an unreadable frame has nothing to detect; the viewer says why
                    with self._wake:
                        self._unreadable.add(index)
                        self._running = None
                        self._wake.notify_all()
                        self._emit(self._state_locked())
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
                self._emit(self._state_locked())

    def _load_checkpoint(self, checkpoint: Path) -> None:
        with self._wake:
            self._emit(self._state_locked())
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
            self._emit(self._state_locked())

    def _crop(self, frame: Frame, detections) -> _FrameDetections:
        detections = sorted(detections, key=lambda d: -d.score)[: self.max_detections]
        posed = tuple(_CroppedDetection.of(d) for d in detections if d.pose is not None)
        unposed = tuple(f"{CLASS_NAMES[d.class_id]} {d.score:.2f}: {d.fit.reason}"
                        for d in detections if d.pose is None)
        return _FrameDetections(frame.depth_m.shape, posed, unposed)
