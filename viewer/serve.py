"""``nocs-studio view``: open a path, start the app, print the URL and serve until interrupted."""

from __future__ import annotations

import sys
import threading
from pathlib import Path

from nocs_studio.errors import DataError, NocsError
from nocs_studio.io.sources import open_source

from .predictions import ResultsPredictions


def run_viewer(
    path: str | Path,
    *,
    results_dir: str | Path | None = None,
    model: str | Path | None = None,
    device: str = "auto",
    gts_dir: str | Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    stop_event: threading.Event | None = None,
    model_note: str | None = None,
) -> None:
    """Serve the viewer for ``path`` until Ctrl-C (or ``stop_event`` is set).

    Bad input (nothing to open, unreadable results, a missing checkpoint file) raises
    ``DataError`` before the server starts; per-frame problems and a checkpoint that does not
    load show in the UI (and the terminal) and the server keeps running.

    Args:
        path: what to open (``nocs_studio.io.open_source``).
        results_dir: folder of results pickles to show as detections.
        model: a checkpoint to run on the frames instead (in the background, cached per frame).
        device: torch device of the model (``"auto"``: CUDA when available).
        gts_dir: GT pickles folder of a NOCS dataset.
        host: interface to bind.
        port: port (0: a free one).
        stop_event: serve until it is set (tests); Ctrl-C otherwise.
        model_note: a line for the terminal once ``path`` has opened (e.g. why this model runs).
    """
    if results_dir is not None and model is not None:
        raise DataError(model, "give --model or --results, not both")
    if model is not None and not Path(model).is_file():
        raise DataError(model, "checkpoint not found" if not Path(model).exists() else "is not a file")
    source = open_source(path, gts_dir=gts_dir)
    note = source.skipped_frames_note()
    if note:
        print(note, file=sys.stderr)
    if model_note is not None:
        print(model_note, file=sys.stderr)
    predictions = ResultsPredictions(results_dir, source.frame_ids) if results_dir is not None else None
    if model is not None:
        from .model_predictions import ModelPredictions

        predictions = ModelPredictions(model, device=device)
        reported: set[str] = set()

        @predictions.on_state
        def _(state) -> None:
            if state.error is not None and state.error not in reported:
                reported.add(state.error)
                print(f"error: {state.error} (the viewer keeps serving the frames)", file=sys.stderr, flush=True)
    try:
        from .app import App  # viser loads only once the input is known to be good
    except ModuleNotFoundError as exc:
        if exc.name != "viser":
            raise
        raise NocsError("the viewer needs viser: pip install viser") from None

    app = App(source, predictions, host=host, port=port)
    print(f"{source.kind} {source.root}: {len(source)} frames", file=sys.stderr)
    if getattr(predictions, "unmatched", 0):
        print(f"note: {predictions.unmatched} results match no frame of {source.root}", file=sys.stderr)
    print(f"viewer at {app.url}  (Ctrl-C to stop)", flush=True)
    serve_until_stopped(app, stop_event)


def local_url(server) -> str:
    """The URL a browser on this machine opens for a viser ``server`` (0.0.0.0 shown as 127.0.0.1)."""
    host = server.get_host()
    return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{server.get_port()}"


def serve_until_stopped(app, stop_event: threading.Event | None = None) -> None:
    """Keep serving ``app`` until Ctrl-C or ``stop_event``; then stop it."""
    stop_event = stop_event or threading.Event()
    try:
        while not stop_event.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
