"""``nocs-studio annotate SEQ --serve``: open the session, start the annotation app, serve until interrupted."""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

from nocs_studio.errors import DataError, NocsError

from .serve import serve_until_stopped


def serve_annotation(
    sequence: str | Path,
    *,
    project_dir: str | Path | None = None,
    track: bool = False,
    frame: str | None = None,
    checkpoint: str | Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    stop_event: threading.Event | None = None,
    ready: threading.Event | None = None,
) -> None:
    """Serve the annotation mode for ``sequence`` until Ctrl-C (or ``stop_event`` is set).

    Bad input (no sequence, a damaged project, a missing checkpoint) raises ``DataError`` /
    ``NocsError`` before the server starts.

    Args:
        sequence: the frame folder (REAL275 layout) or RGB-D folder (``annotate.open_frames``).
        project_dir: the project folder (default: ``SEQ_annotation`` beside it; one frame's:
            ``SEQ_annotation/frame_<NAME>``).
        track: track the camera even when the sequence has poses (first reconstruction only).
        frame: annotate only this frame of the folder, as its own scene.
        checkpoint: a model checkpoint (``Propose from model``, the Retrain panel's base).
        host: interface to bind.
        port: port (0: a free one).
        stop_event: serve until it is set (tests); Ctrl-C otherwise.
        ready: set once the server is up (tests).
    """
    from annotate.cli_command import _progress_bar
    from annotate.session import AnnotationSession

    if checkpoint is not None and not Path(checkpoint).is_file():
        raise DataError(checkpoint, "checkpoint not found" if not Path(checkpoint).exists() else "is not a file")
    try:
        import viser  # noqa: F401  (checked before the reconstruction's wait)
    except ModuleNotFoundError:
        raise NocsError("the annotation mode needs viser: pip install viser") from None
    session = AnnotationSession.open(sequence, project_dir=project_dir, track=track, frame=frame,
                                     progress=_progress_bar("reconstruct"))
    try:
        from .annotation_app import AnnotationApp

        app = AnnotationApp(session, host=host, port=port, checkpoint=checkpoint)
    except BaseException:
        session.close()
        raise
    for warning in session.reconstruction.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print(f"annotating {sequence} ({len(session.sequence)} frames), project {session.project_dir}", file=sys.stderr)
    print(f"annotation at {app.url}  (Ctrl-C to stop)", flush=True)
    if ready is not None:
        ready.set()
    serve_until_stopped(app, stop_event)


def run_annotate_serve(args: argparse.Namespace) -> int:
    """The ``--serve`` branch of ``nocs-studio annotate`` (the other options edit from the command line)."""
    given = [flag for flag, value in (("--click", args.click), ("--mesh", args.mesh), ("--export", args.export),
                                      ("--review", getattr(args, "review", False))) if value]
    if given:
        raise NocsError(f"--serve opens the browser UI: drop {', '.join(given)} (they apply without --serve)")
    serve_annotation(args.sequence, project_dir=args.project, track=args.track, frame=getattr(args, "frame", None),
                     checkpoint=args.model, host=args.host, port=args.port)
    return 0
