"""``nocs-studio annotate``: the engine side of the annotation command (`--serve` starts the viewer's annotation mode)."""

from __future__ import annotations

import argparse
import json
import math
import sys

from nocs_studio.categories import CLASS_IDS
from nocs_studio.errors import NocsError


def _class_id(text: str) -> int:
    if text.isdigit() and 1 <= int(text) < len(CLASS_IDS):
        return int(text)
    if text in CLASS_IDS and CLASS_IDS[text] > 0:
        return CLASS_IDS[text]
    raise NocsError(f"--click CLASS must be a class name ({', '.join(list(CLASS_IDS)[1:])}) or id 1..6, got {text!r}")


def _progress_bar(description: str):
    from tqdm import tqdm

    bar = None

    def update(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, unit="frame", desc=description, file=sys.stderr, leave=False)
        bar.n = done
        bar.refresh()
        if done == total:
            bar.close()

    return update


def _click_frame(session, name: str) -> int:
    """The index of ``--click``'s FRAME: an index into the session's frames or a frame's name."""
    ids = session.sequence.frame_ids
    names = [f.rpartition("/")[2] for f in ids]
    if name in ids or name in names:
        return ids.index(name) if name in ids else names.index(name)
    if name.lstrip("-").isdigit() and 0 <= int(name) < len(ids):
        return int(name)
    raise NocsError(f"--click FRAME must be an index in 0..{len(ids) - 1} or a frame name "
                    f"({', '.join(names[:4])}{', ...' if len(names) > 4 else ''}), got {name!r}")


def run_annotate_command(args: argparse.Namespace) -> int:
    """Open the sequence and project, apply ``--click``, print the state as JSON, ``--export``."""
    from .init_objects import InitError
    from .session import AnnotationSession

    if args.mesh and not args.click:
        raise NocsError("--mesh only applies with --click")
    if getattr(args, "rebuild_journal", False):  # needs only the project folder: no frames are read
        from .store import rebuild_journal

        if args.project is None:
            raise NocsError("--rebuild-journal needs --project DIR (the project folder its warning names)")
        print(rebuild_journal(args.project), file=sys.stderr)
        return 0
    click = None
    if args.click:
        frame, u, v, name = args.click
        try:
            click = (frame, float(u), float(v), _class_id(name))
        except ValueError as error:
            raise NocsError(f"--click FRAME U V CLASS: U V are numbers ({error})") from None
        if not (math.isfinite(click[1]) and math.isfinite(click[2])):
            raise NocsError(f"--click FRAME U V CLASS: U V must be finite pixel coordinates, got {u} {v}")
    with AnnotationSession.open(args.sequence, project_dir=args.project, track=args.track,
                                frame=getattr(args, "frame", None), progress=_progress_bar("reconstruct")) as session:
        for index, problem in sorted(session.depth_problems.items()):
            print(f"warning: frame {index} has no depth ({problem}): not fused; exported with empty depth",
                  file=sys.stderr)
        for warning in session.store.warnings:  # a rebuilt snapshot, a cut-off last line, a read-only project
            print(f"warning: {warning}", file=sys.stderr)
        tracked = session.reconstruction.quality.tracked
        if session.reconstruction.pose_source == "odometry" and tracked.sum() < 0.5 * len(tracked):
            print(f"warning: the camera was tracked in {int(tracked.sum())} of {len(tracked)} frames: if these are "
                  "unrelated captures, label them one by one (--frame NAME)", file=sys.stderr)
        if click is not None:
            name, u, v, class_id = click
            frame = _click_frame(session, name)
            try:
                object_id, result = session.add_object_from_click(frame, u, v, class_id=class_id, mesh_path=args.mesh,
                                                                  instance_name=args.name)
            except InitError as error:
                raise NocsError(f"--click: {error}") from None
            for warning in result.warnings if result is not None else ():
                print(f"warning: {warning}", file=sys.stderr)
            print(f"added {object_id}: fitness {result.fitness:.2f}, rms {1000 * result.rmse_m:.1f} mm", file=sys.stderr)
        if getattr(args, "review", False):
            from .quality import review_frames

            report = review_frames(session, progress=_progress_bar("review"))
            for frame in report.frames:
                if frame.flags:
                    print(f"flagged frame {frame.index} ({frame.frame_id}): {', '.join(frame.flags)}", file=sys.stderr)
            print(f"reviewed {len(report.frames)} frames: {len(report.flagged)} flagged", file=sys.stderr)
        print(json.dumps(session.summary(), indent=1))
        if args.export:
            summary = session.export(args.export, split=args.split, bop=args.bop, progress=_progress_bar("export"))
            print(f"exported {summary.frames} frames, {summary.objects} objects to {summary.root}", file=sys.stderr)
    return 0
