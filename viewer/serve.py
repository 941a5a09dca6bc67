"""``nocs-studio view``: open a path, start the app, print the URL and serve until interrupted."""

from __future__ import annotations

import sys
import threading
from pathlib import Path

from nocs_studio.errors import NocsError

from .predictions import ResultsPredictions
from .sources import open_source


def run_viewer(
    path: str | Path,
    *,
    results_dir: str | Path | None = None,
    gts_dir: str | Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    stop_event: threading.Event | None = None,
) -> None:
    """Serve the viewer for ``path`` until Ctrl-C (or ``stop_event`` is set).

    Bad input (nothing to open, unreadable results) raises ``DataError`` before the server
    starts; per-frame problems show in the UI and the server keeps running.
    """
    source = open_source(path, gts_dir=gts_dir)
    predictions = ResultsPredictions(results_dir, source.frame_ids) if results_dir is not None else None
    try:
        from .app import App  # viser loads only once the input is known to be good
    except ModuleNotFoundError as exc:
        if exc.name != "viser":
            raise
        raise NocsError("the viewer needs viser: pip install viser") from None

    app = App(source, predictions, host=host, port=port)
    print(f"{source.kind} {source.root}: {len(source)} frames", file=sys.stderr)
    if predictions is not None and predictions.unmatched:
        print(f"note: {predictions.unmatched} results match no frame of {source.root}", file=sys.stderr)
    print(f"viewer at {app.url}  (Ctrl-C to stop)", flush=True)
    stop_event = stop_event or threading.Event()
    try:
        while not stop_event.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
