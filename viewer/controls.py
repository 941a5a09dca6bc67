"""Playback and filter controls: frame slider, play/pause, step, score threshold, classes, layers.

The widgets come in two parts so that the 2D images can sit between them: the playback row and
the NOCS-colour toggle at the top of the panel (``Controls(...)``), the settings in folded
folders further down (``add_settings``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import viser

from nocs_studio.categories import CLASS_NAMES, OBJECT_CLASS_IDS
from nocs_studio.evaluate import IOU_METHODS

from .display import DEFAULT_SCORE_THRESHOLD, LAYERS, LAYERS_OFF_AT_START, DisplayOptions

TOP_LAYER = "NOCS colours"
"""The layer whose toggle sits at the top of the panel: one click shows the 3D points in NOCS colours."""
WAIT_POLL_S = 0.05
"""How often paused-for-the-model playback looks again whether the next frame is ready."""


class Controls:
    """The control widgets; ``on_frame`` and ``on_options`` callbacks fire on user (or Python) changes.

    Playback steps one frame per 1/FPS seconds; with a ready check (``set_ready_check``) and
    "Wait for the model" on, it does not step onto a frame whose detections are still being
    computed, and ``on_wait`` callbacks say which frame it waits for (None: no longer waiting).

    Args:
        server: the viser server.
        frame_count: number of frames (at least 1).
        fps: initial playback speed.
    """

    def __init__(self, server: viser.ViserServer, *, frame_count: int, fps: float = 5.0):
        self._gui = server.gui
        gui = self._gui
        self._frame_callbacks: list[Callable[[int], None]] = []
        self._option_callbacks: list[Callable[[], None]] = []
        self._wait_callbacks: list[Callable[[int | None], None]] = []
        self._ready: Callable[[int], bool] | None = None
        self._waiting: int | None = None
        self._playing = threading.Event()
        self._play_lock = threading.Lock()  # pausing excludes a step or a wait starting meanwhile
        self._stopped = threading.Event()
        self._fps = fps
        last = max(0, frame_count - 1)
        self._last = last
        self.status = gui.add_markdown("")
        self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
        self.step = gui.add_button_group("Step", ("Prev", "Next"))
        self.frame = gui.add_slider("Frame", min=0, max=max(1, last), step=1, initial_value=0,
                                    disabled=frame_count < 2)
        self.layers = {TOP_LAYER: gui.add_checkbox(
            TOP_LAYER, initial_value=TOP_LAYER not in LAYERS_OFF_AT_START,
            hint="3D points of the objects in their NOCS colour (predicted, else the ground truth's)")}

        @self.frame.on_update
        def _(_event) -> None:
            for callback in self._frame_callbacks:
                callback(int(self.frame.value))

        @self.play.on_click
        def _(_event) -> None:
            self.set_playing(not self._playing.is_set())

        @self.step.on_click
        def _(event) -> None:
            self.step_frames(-1 if event.target.value == "Prev" else 1)

        self.layers[TOP_LAYER].on_update(lambda _event: self._options_changed())
        self.fps = self.wait_for_model = self.score = self.protocol = None
        self.classes: dict = {}

    def add_settings(self) -> None:
        """Add the folded settings folders (speed, filters, layers) where the panel is now."""
        gui = self._gui
        with gui.add_folder("Playback", expand_by_default=False):
            self.fps = gui.add_number("FPS", initial_value=self._fps, min=0.5, max=30.0, step=0.5)
            self.wait_for_model = gui.add_checkbox(
                "Wait for the model", initial_value=True, visible=self._ready is not None,
                hint="Play does not step onto a frame whose detections are still being computed")
        with gui.add_folder("Filter", expand_by_default=False):
            self.score = gui.add_slider("Score threshold", min=0.0, max=1.0, step=0.05,
                                        initial_value=DEFAULT_SCORE_THRESHOLD)
            self.protocol = gui.add_dropdown("IoU protocol", IOU_METHODS, initial_value=IOU_METHODS[0],
                                             hint="3D IoU of the table: exact (oriented boxes), fixed "
                                             "(axis-aligned), nocs2019 (the public code's)")
            self.classes = {c: gui.add_checkbox(CLASS_NAMES[c], initial_value=True) for c in OBJECT_CLASS_IDS}
        with gui.add_folder("Layers", expand_by_default=False):
            for name in LAYERS:
                if name not in self.layers:
                    self.layers[name] = gui.add_checkbox(name, initial_value=name not in LAYERS_OFF_AT_START)
        self.layers = {name: self.layers[name] for name in LAYERS}  # in LAYERS' order
        for handle in (self.score, self.protocol, *self.classes.values(),
                       *(h for name, h in self.layers.items() if name != TOP_LAYER)):
            handle.on_update(lambda _event: self._options_changed())
        threading.Thread(target=self._play_loop, name="viewer-playback", daemon=True).start()

    def on_frame(self, callback: Callable[[int], None]) -> Callable[[int], None]:
        """Decorator: ``callback(index)`` after the frame changes."""
        self._frame_callbacks.append(callback)
        return callback

    def on_options(self, callback: Callable[[], None]) -> Callable[[], None]:
        """Decorator: ``callback()`` after the score threshold, the protocol, a class or a layer changes."""
        self._option_callbacks.append(callback)
        return callback

    def on_wait(self, callback: Callable[[int | None], None]) -> Callable[[int | None], None]:
        """Decorator: ``callback(index)`` when playback starts waiting for frame ``index``, ``callback(None)``
        when it stops waiting."""
        self._wait_callbacks.append(callback)
        return callback

    def set_ready_check(self, ready: Callable[[int], bool]) -> None:
        """Playback asks ``ready(index)`` before stepping onto frame ``index`` (shows "Wait for the model")."""
        self._ready = ready
        if self.wait_for_model is not None:
            self.wait_for_model.visible = True

    @property
    def waiting_for(self) -> int | None:
        """The frame playback waits for (its detections are pending), or None."""
        return self._waiting

    def _options_changed(self) -> None:
        for callback in self._option_callbacks:
            callback()

    def options(self, *, selected: int | None) -> DisplayOptions:
        """The current display options, with ``selected`` from the object table."""
        return DisplayOptions(
            score_threshold=float(self.score.value),
            classes=frozenset(c for c, box in self.classes.items() if box.value),
            layers=frozenset(name for name, box in self.layers.items() if box.value),
            selected=selected,
            iou_method=str(self.protocol.value),
        )

    @property
    def playing(self) -> bool:
        return self._playing.is_set()

    def set_playing(self, playing: bool) -> None:
        """Start or pause playback (the button shows the other action)."""
        with self._play_lock:
            if playing:
                self._playing.set()
            else:
                self._playing.clear()
                self._set_waiting(None)
        self.play.label = "Pause" if playing else "Play"
        self.play.icon = viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY

    def step_frames(self, delta: int) -> None:
        """Move ``delta`` frames, wrapping around (fires ``on_frame``)."""
        count = self._last + 1
        self.frame.value = (int(self.frame.value) + delta) % count

    def stop(self) -> None:
        """End the playback thread."""
        self._stopped.set()
        self._playing.set()  # wake it so that it sees the stop

    def _set_waiting(self, index: int | None) -> None:
        if index == self._waiting:
            return
        self._waiting = index
        for callback in self._wait_callbacks:
            callback(index)

    def _play_loop(self) -> None:
        while not self._stopped.is_set():
            self._playing.wait()
            if self._stopped.is_set():
                return
            start = time.perf_counter()
            following = (int(self.frame.value) + 1) % (self._last + 1)
            if self._ready is not None and self.wait_for_model.value and not self._ready(following):
                with self._play_lock:
                    if self._playing.is_set():
                        self._set_waiting(following)
                self._stopped.wait(WAIT_POLL_S)
                continue
            with self._play_lock:  # a pause that returned has stopped playback: no step after it
                if self._stopped.is_set() or not self._playing.is_set():
                    continue
                self._set_waiting(None)
                self.step_frames(1)
            delay = 1.0 / max(0.5, float(self.fps.value)) - (time.perf_counter() - start)
            self._stopped.wait(max(0.0, delay))
