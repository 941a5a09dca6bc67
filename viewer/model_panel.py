"""The "Model" panel: checkpoint choice, what the background inference is doing, and its progress."""

from __future__ import annotations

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


class ModelPanel:
    """Checkpoint dropdown, status and progress; ``on_checkpoint`` callbacks get the chosen file.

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
            self.progress = gui.add_progress_bar(0.0, visible=False)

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
        busy = state.running is not None or state.queued > 0
        self.progress.visible = busy and state.error is None
        if busy:
            running = int(state.running is not None)
            self.progress.value = 100.0 * state.done / max(1, state.done + state.queued + running)
            self.progress.animated = bool(running)


def _label(path: Path, checkpoints: list[Path]) -> str:
    """The file name, with its folder where two offered files share a name."""
    same_name = sum(p.name == path.name for p in checkpoints) > 1
    return f"{path.parent.name}/{path.name}" if same_name else path.name
