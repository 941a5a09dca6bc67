"""``App``: wires the frame source, the prediction source and the panels of one viser server."""

from __future__ import annotations

import threading
import time

import viser

from nocs_studio.categories import CLASS_NAMES

from .controls import Controls
from .display import DisplayOptions, shown_detections
from .frame_cache import FrameCache, PreparedFrame
from .image_panel import ImagePanel
from .map_panel import MapPanel
from .model_predictions import ModelPredictions, find_checkpoints
from .object_rows import ObjectRow, object_rows
from .object_table import ObjectTable
from .predictions import PredictionSource
from .scene_panel import ScenePanel
from .serve import local_url
from nocs_studio.io.sources import FrameSource


PANEL_WIDTH_PX = 400
"""Width of the control panel, docked on the right: the 2D images take its width."""


class App:
    """The inspection viewer of one frame source.

    All GUI and scene state lives on the server, so every browser tab shows the same frame and
    controls. Frame changes are serialised (viser runs callbacks in a thread pool).

    Args:
        source: the frames (``nocs_studio.io.open_source``).
        predictions: the detections (``ResultsPredictions``, ``ModelPredictions``: then a Model
            panel with the checkpoint choice and the inference's progress), or None.
        host: interface to bind; 127.0.0.1 keeps the data on this machine.
        port: port (0 picks a free one; read ``port``).
        cache_frames: prepared frames kept in memory.
        point_budget: most points sent per frame.
        panel_width: width of the 2D panel images in pixels (about the panel's, so that they are sharp).
        prefetch: frames after the shown one to prepare in the background (0: none).
        verbose: let viser print its banner.

    Attributes:
        server: the viser server.
        cache: the prepared-frame cache.
        map_panel: the mAP over the frames seen (``viewer.map_panel.MapPanel``).
        model_panel: checkpoint choice and inference status (``ModelPredictions`` only, else None).
        model_progress: "k/N frames ready" and a bar at the top (``ModelPredictions`` only, else None).
        last_update_s: seconds the last frame change took from the change to the scene update
            being queued for sending.
    """

    def __init__(
        self,
        source: FrameSource,
        predictions: PredictionSource | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        cache_frames: int = 32,
        point_budget: int = 60_000,
        panel_width: int = 400,
        prefetch: int = 2,
        verbose: bool = False,
    ):
        self.source = source
        self.predictions = predictions
        self.server = viser.ViserServer(host=host, port=port, label="NOCS Studio", verbose=verbose)
        self.server.gui.configure_theme(control_width="large")
        # Docked, so that the 3D view has the rest of the window rather than lying under the panel.
        self.server.gui.main_panel.dock_right()
        self.server.gui.main_panel.set_width(PANEL_WIDTH_PX)
        self.cache = FrameCache(source, predictions, max_frames=cache_frames, point_budget=point_budget,
                                panel_width=panel_width)
        self._lock = threading.RLock()
        self._selected: int | None = None
        self._rows_by_method: dict[tuple[int, str], tuple[ObjectRow, ...]] = {}
        self.current: PreparedFrame | None = None
        self.last_update_s = 0.0
        self.prefetch = prefetch
        self.frames_shown = 0

        gui = self.server.gui
        # Top to bottom: what is shown and the playback, the model's progress, the 2D images (in
        # view without scrolling), then the folded settings, the objects, the mAP and the model.
        self.title = gui.add_markdown(self._title())
        self.controls = Controls(self.server, frame_count=len(source))
        self.model_progress = None
        if isinstance(predictions, ModelPredictions):
            from .model_panel import ModelProgress

            self.model_progress = ModelProgress(self.server)
            self.controls.set_ready_check(predictions.is_ready)
            self.controls.on_wait(self.model_progress.set_waiting)
        self.images = ImagePanel(self.server)
        self.controls.add_settings()
        self.table = ObjectTable(self.server)
        self.map_panel = MapPanel(self.server, protocol=str(self.controls.protocol.value))
        self.scene = ScenePanel(self.server, camera_to_world=source.camera_to_world)

        @self.controls.on_frame
        def _(index: int) -> None:
            self.show_frame(index)

        @self.controls.on_options
        def _() -> None:
            self.map_panel.set_protocol(str(self.controls.protocol.value))
            self.refresh()

        @self.scene.on_pick
        def _(index: int) -> None:
            self.select(index)

        @self.table.on_select
        def _(selected: int | None) -> None:
            with self._lock:
                self._selected = selected
                self._draw(update_table=False)

        self.model_panel = None
        if isinstance(predictions, ModelPredictions):
            self._connect_model(predictions)

        self.show_frame(0)

    def _connect_model(self, model: ModelPredictions) -> None:
        """The Model panel, and redraws as the background inference delivers frames."""
        from .model_panel import ModelPanel

        self.model_panel = ModelPanel(self.server, checkpoints=find_checkpoints(model.checkpoint),
                                      initial=model.checkpoint)
        model.on_state(self.model_panel.show)
        model.on_state(self.model_progress.show)
        model.run_ahead(self.source.load, len(self.source))

        @model.on_ready
        def _(index: int) -> None:
            self._model_frame_ready(index)

        @self.model_panel.on_checkpoint
        def _(path) -> None:
            with self._lock:
                model.set_checkpoint(path)
                self.title.content = self._title()
                self.cache.clear()
                self.map_panel.clear()
                index = self.current.index if self.current is not None else 0
                self.current = self.cache.get(index)
                self._draw(update_table=True)

    def _model_frame_ready(self, index: int) -> None:
        """Frame ``index``'s detections arrived: redraw it if shown, count it in the mAP if seen."""
        with self._lock:
            shown = self.current is not None and self.current.index == index
            seen = shown or self.map_panel.has_seen(index)
            if not seen:
                return
            prepared = self.cache.get(index)
            if shown:
                self.current = prepared
                self._draw(update_table=True)
            self.map_panel.add(prepared)

    def _title(self) -> str:
        title = f"**{self.source.kind}** `{self.source.root.name}`, {len(self.source)} frames"
        if self.predictions is not None:
            title += f"; {self.predictions.name}"
        return title

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return local_url(self.server)

    @property
    def options(self) -> DisplayOptions:
        return self.controls.options(selected=self._selected)

    def show_frame(self, index: int) -> PreparedFrame:
        """Show frame ``index`` (also moves the slider); returns what is shown."""
        start = time.perf_counter()
        with self._lock:
            if int(self.controls.frame.value) != index:
                self.controls.frame.value = index  # fires on_frame, which lands here again
                return self.current
            focus = getattr(self.predictions, "focus", None)
            if focus is not None:  # a background source: compute the frame on screen first
                focus(index)
            self.current = self.cache.get(index)
            self._draw(update_table=True)
            self.map_panel.add(self.current)
            self.frames_shown += 1
            self.last_update_s = time.perf_counter() - start
        if self.prefetch:
            self.cache.prefetch([(index + k) % len(self.source) for k in range(1, self.prefetch + 1)])
        return self.current

    def refresh(self) -> None:
        """Redraw the current frame with the current controls."""
        with self._lock:
            if self.current is not None:
                self._draw(update_table=True)

    def select(self, index: int | None) -> None:
        """Select detection ``index`` of the current frame (None clears), as the table does."""
        self.table.select_index(index)

    def _draw(self, *, update_table: bool) -> None:
        prepared = self.current
        if update_table:
            unselected = self.controls.options(selected=None)
            shown = set(shown_detections(prepared, unselected))
            self._selected = self.table.set_rows([r for r in self._rows(prepared, unselected.iou_method)
                                                  if r.index in shown])
        options = self.options
        self.scene.update(prepared, options)
        self.images.update(prepared, options)
        self.controls.status.content = self._status(prepared)

    def _rows(self, prepared: PreparedFrame, iou_method: str) -> tuple[ObjectRow, ...]:
        """The table rows under ``iou_method`` (the prepared ones are "exact"; others are computed)."""
        if iou_method == "exact" or prepared.predictions is None:
            return prepared.rows
        key = (prepared.index, iou_method)
        if key not in self._rows_by_method:
            if len(self._rows_by_method) > 64:
                self._rows_by_method.clear()
            self._rows_by_method[key] = tuple(object_rows(prepared.predictions.objects, prepared.gt,
                                                          iou_method=iou_method))
        return self._rows_by_method[key]

    def _status(self, prepared: PreparedFrame) -> str:
        where = f"Frame {prepared.index + 1}/{len(self.source)} `{prepared.frame_id}`"
        if prepared.error is not None:
            return f"{where}  \n**unreadable**: {prepared.error}"
        if self.predictions is None:
            return where
        model_error = getattr(self.predictions, "error", None)
        if model_error is not None:
            return f"{where}  \n**{model_error}**"
        if prepared.predictions is None:
            return f"{where}  \nno detections for this frame"
        if prepared.predictions.pending:
            return f"{where}  \nthe model has not reached this frame yet (GT boxes only)"
        counts: dict[str, int] = {}
        for obj in prepared.predictions.objects:
            counts[CLASS_NAMES[obj.class_id]] = counts.get(CLASS_NAMES[obj.class_id], 0) + 1
        summary = ", ".join(f"{n} {name}" for name, n in counts.items()) or "none"
        unposed = prepared.predictions.unposed
        if unposed:
            summary += f"; {len(unposed)} without a pose (e.g. {unposed[0]})"
        return f"{where}  \ndetections: {summary}"

    def stop(self) -> None:
        """Stop playback and the server (frees the port)."""
        self.controls.stop()
        if isinstance(self.predictions, ModelPredictions):
            self.predictions.close()  # before the server: its worker updates the GUI
        self.map_panel.stop()
        self.cache.close()
        self.server.stop()
