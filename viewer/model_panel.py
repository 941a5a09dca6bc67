"""The model's widgets: its progress at the top of the panel ("k/N frames ready") and the "Model"
folder (checkpoint choice, what the background inference is doing)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

import viser

from .model_predictions import ModelState


def state_markdown(state: ModelState) -> str:
    """One or two lines on the model source's state (the error in bold when the checkpoint fails)."""
    name = f"`{state.checkpoint.name}`"
    if state.error is not None:
        return f"**checkpoint does not load**: {state.error}"
    if not state.loaded:
        return f"loading {name}..."
    text = f"{name}: {state.done} frames done"
    if state.running is not None:
        text += f", running frame {state.running + 1}"
    if state.queued:
        text += f", {state.queued} queued"
    if state.last_frame_s:
        text += f"  \nlast frame {state.last_frame_s:.2f} s (network and fits)"
    return text


def progress_markdown(state: ModelState, *, waiting_for: int | None = None) -> str:
    """The progress line: frames ready of the sequence, what runs, and the frame playback waits for."""
    if state.error is not None:
        return "**the model does not run**: see the Model folder"
    if not state.loaded:
        text = f"loading the model `{state.checkpoint.name}`..."
    elif state.total is not None:
        text = f"**{state.done}/{state.total}** frames ready"
    else:
        text = f"**{state.done}** frames ready"
    if state.loaded and state.running is not None:
        text += f", computing frame {state.running + 1}"
        if state.last_frame_s:
            text += f" ({state.last_frame_s:.1f} s a frame)"
    if waiting_for is not None:
        text += f"  \nPlay waits for frame {waiting_for + 1}'s detections"
    return text


class ModelProgress:
    """The background model run's progress: a line of text and a bar (``gui.add_progress_bar``).

    The bar shows frames ready out of the sequence (with ``ModelPredictions.run_ahead``), else
    out of the frames asked for; it hides when nothing is left to do. Safe from any thread.
    """

    def __init__(self, server: viser.ViserServer):
        gui = server.gui
        self._lock = threading.Lock()
        self._state: ModelState | None = None
        self._waiting: int | None = None
        self.text = gui.add_markdown("")
        self.bar = gui.add_progress_bar(0.0, visible=False)

    def show(self, state: ModelState) -> None:
        """Show the model source's ``state``."""
        with self._lock:
            self._state = state
            self._render()

    def set_waiting(self, index: int | None) -> None:
        """Say that playback waits for frame ``index`` (None: it does not)."""
        with self._lock:
            self._waiting = index
            self._render()

    def _render(self) -> None:
        state = self._state
        if state is None:
            return
        self.text.content = progress_markdown(state, waiting_for=self._waiting)
        running = int(state.running is not None)
        if state.total is not None:
            total, left = state.total, state.done < state.total
        else:
            total, left = state.done + state.queued + running, bool(running or state.queued)
        self.bar.visible = left and state.error is None
        if self.bar.visible:
            self.bar.value = 100.0 * min(state.done, total) / max(1, total)
            self.bar.animated = bool(running)


class ModelPanel:
    """Checkpoint dropdown and status; ``on_checkpoint`` callbacks get the chosen file.

    Args:
        server: the viser server.
        checkpoints: the files offered (only these can be chosen from the browser).
        initial: the one in use.
    """

    def __init__(self, server: viser.ViserServer, *, checkpoints: list[Path], initial: Path):
        gui = server.gui
        self._by_label = {_label(p, checkpoints): p for p in checkpoints}
        self._callbacks: list[Callable[[Path], None]] = []
        with gui.add_folder("Model"):
            self.checkpoint = gui.add_dropdown("Checkpoint", tuple(self._by_label),
                                               initial_value=_label(initial, checkpoints))
            self.status = gui.add_markdown("")

        @self.checkpoint.on_update
        def _(_event) -> None:
            for callback in self._callbacks:
                callback(self._by_label[self.checkpoint.value])

    def on_checkpoint(self, callback: Callable[[Path], None]) -> Callable[[Path], None]:
        """Decorator: ``callback(path)`` when another checkpoint is chosen."""
        self._callbacks.append(callback)
        return callback

    def show(self, state: ModelState) -> None:
        """Show ``state`` (safe from any thread)."""
        self.status.content = state_markdown(state)


def _label(path: Path, checkpoints: list[Path]) -> str:
    """The file name, with its folder where two offered files share a name."""
    same_name = sum(p.name == path.name for p in checkpoints) > 1
    return f"{path.parent.name}/{path.name}" if same_name else path.name
