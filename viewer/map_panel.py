"""The "mAP (frames seen)" panel: the 8 metrics and plotly AP curves, recomputed in the background.

Every frame shown with detections adds its ``ImageResult``; a worker thread re-evaluates when the
seen set or the protocol changes, coalescing bursts (playback) into one evaluation, so frame
changes never wait for it.
"""

from __future__ import annotations

import threading

import numpy as np
import viser

from nocs_studio.evaluate import EvalReport
from nocs_studio.io.results import ImageResult

from .frame_cache import PreparedFrame
from .map_summary import ap_figure, evaluate_seen, image_result, metrics_markdown


class MapPanel:
    """GUI of the running mAP; ``add(prepared)`` after each frame shown.

    Args:
        server: the viser server.
        protocol: the evaluation protocol at start (``nocs_studio.evaluate.PROTOCOLS``).

    Attributes:
        report: the latest ``EvalReport`` (None before any frame with detections).
        evaluations: how many evaluations ran (for tests).
    """

    def __init__(self, server: viser.ViserServer, *, protocol: str = "exact"):
        import plotly.graph_objects as go

        gui = server.gui
        self._results: dict[int, ImageResult] = {}
        self._frames_seen: set[int] = set()
        self._protocol = protocol
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._requested = 0
        self._done = 0
        self._stopped = False
        self.report: EvalReport | None = None
        self.evaluations = 0
        with gui.add_folder("mAP (frames seen)", expand_by_default=False):
            self.metrics = gui.add_markdown(metrics_markdown(None, frames_seen=0))
            self.reset = gui.add_button("Reset frames seen")
            self.plot = gui.add_plotly(go.Figure(), aspect=0.6, visible=False)

        @self.reset.on_click
        def _(_event) -> None:
            self.clear()

        self._thread = threading.Thread(target=self._work, name="viewer-map", daemon=True)
        self._thread.start()

    def add(self, prepared: PreparedFrame) -> None:
        """Count ``prepared`` as seen (replacing what an earlier visit of the frame gave)."""
        result = image_result(prepared) if prepared.error is None else None
        with self._changed:
            self._frames_seen.add(prepared.index)
            old = self._results.get(prepared.index)
            if result is None:
                if old is None:
                    return
                del self._results[prepared.index]
            elif old is not None and _same(old, result):
                return
            else:
                self._results[prepared.index] = result
            self._request()

    def has_seen(self, index: int) -> bool:
        """Whether frame ``index`` was shown since the last reset."""
        with self._changed:
            return index in self._frames_seen

    def set_protocol(self, protocol: str) -> None:
        """Evaluate under ``protocol`` from now on."""
        with self._changed:
            if protocol != self._protocol:
                self._protocol = protocol
                self._request()

    def clear(self) -> None:
        """Forget the frames seen."""
        with self._changed:
            self._results.clear()
            self._frames_seen.clear()
            self._request()

    def wait(self, timeout_s: float = 30.0) -> bool:
        """Block until the evaluations asked for so far are shown (tests); False on timeout."""
        with self._changed:
            target = self._requested
            return self._changed.wait_for(lambda: self._done >= target, timeout=timeout_s)

    def stop(self) -> None:
        """End the worker (waits for an evaluation in flight, so nothing updates a stopped server)."""
        with self._changed:
            self._stopped = True
            self._changed.notify_all()
        self._thread.join(timeout=30)

    def _request(self) -> None:
        self._requested += 1
        self._changed.notify_all()

    def _work(self) -> None:
        while True:
            with self._changed:
                self._changed.wait_for(lambda: self._stopped or self._done < self._requested)
                if self._stopped:
                    return
                target = self._requested
                results, protocol, seen = dict(self._results), self._protocol, len(self._frames_seen)
            report = evaluate_seen(results, protocol=protocol)
            if self._stopped:
                return
            self._show(report, seen)
            with self._changed:
                self.report = report
                self.evaluations += 1
                self._done = target
                self._changed.notify_all()

    def _show(self, report: EvalReport | None, frames_seen: int) -> None:
        self.metrics.content = metrics_markdown(report, frames_seen=frames_seen)
        if report is None:
            self.plot.visible = False
            return
        self.plot.figure = ap_figure(report)
        self.plot.visible = True


def _same(a: ImageResult, b: ImageResult) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in
               ("gt_class_ids", "gt_rts", "pred_class_ids", "pred_scores", "pred_rts", "pred_scales"))
