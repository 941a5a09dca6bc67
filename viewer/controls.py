"""Playback and filter controls: frame slider, play/pause, step, score threshold, classes, layers."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import viser

from nocs_studio.categories import CLASS_NAMES, OBJECT_CLASS_IDS
from nocs_studio.evaluate import IOU_METHODS

from .display import LAYERS, LAYERS_OFF_AT_START, DisplayOptions


class Controls:
    """The control widgets; ``on_frame`` and ``on_options`` callbacks fire on user (or Python) changes.

    Args:
        server: the viser server.
        frame_count: number of frames (at least 1).
        fps: initial playback speed.
    """

    def __init__(self, server: viser.ViserServer, *, frame_count: int, fps: float = 5.0):
        gui = server.gui
        self._frame_callbacks: list[Callable[[int], None]] = []
        self._option_callbacks: list[Callable[[], None]] = []
        self._playing = threading.Event()
        self._stopped = threading.Event()
        last = max(0, frame_count - 1)
        with gui.add_folder("Playback"):
            self.status = gui.add_markdown("")
            self.frame = gui.add_slider("Frame", min=0, max=max(1, last), step=1, initial_value=0,
                                        disabled=frame_count < 2)
            self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.step = gui.add_button_group("Step", ("Prev", "Next"))
            self.fps = gui.add_number("FPS", initial_value=fps, min=0.5, max=30.0, step=0.5)
        with gui.add_folder("Filter"):
            self.score = gui.add_slider("Score threshold", min=0.0, max=1.0, step=0.05, initial_value=0.0)
            self.protocol = gui.add_dropdown("IoU protocol", IOU_METHODS, initial_value=IOU_METHODS[0],
                                             hint="3D IoU of the table: exact (oriented boxes), fixed "
                                             "(axis-aligned), nocs2019 (the public code's)")
            self.classes = {c: gui.add_checkbox(CLASS_NAMES[c], initial_value=True) for c in OBJECT_CLASS_IDS}
        with gui.add_folder("Layers"):
            self.layers = {name: gui.add_checkbox(name, initial_value=name not in LAYERS_OFF_AT_START)
                           for name in LAYERS}
        self._last = last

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

        for handle in (self.score, self.protocol, *self.classes.values(), *self.layers.values()):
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
        if playing:
            self._playing.set()
        else:
            self._playing.clear()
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

    def _play_loop(self) -> None:
        while not self._stopped.is_set():
            self._playing.wait()
            if self._stopped.is_set():
                return
            start = time.perf_counter()
            self.step_frames(1)
            delay = 1.0 / max(0.5, float(self.fps.value)) - (time.perf_counter() - start)
            self._stopped.wait(max(0.0, delay))
