"""The ``nocs-studio`` command line: thin subcommands that parse, call the library and print.

Errors caused by the input (``NocsError``) are printed as one line on stderr with exit code 2;
``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from . import __version__
from .errors import NocsError

PROTOCOL_NAMES = ("exact", "fixed", "nocs2019")


def _cmd_eval(args: argparse.Namespace) -> int:
    from .io.atomic import atomic_write_text
    from .io.results import load_results_dir

    results = load_results_dir(args.results_dir)   # bad input is reported before heavy imports
    from .evaluate import evaluate

    report = evaluate(results, protocol=args.protocol)
    print(report.format_table())
    if args.json:
        atomic_write_text(args.json, json.dumps(report.to_dict(), indent=2) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    if args.plots:
        for path in report.write_plots(args.plots):
            print(f"wrote {path}", file=sys.stderr)
    return 0


def _cmd_gt_poses(args: argparse.Namespace) -> int:
    from .io.gt_poses import write_gt_poses

    for path in write_gt_poses(args.data_dir, args.out, seed=args.seed, obj_models_dir=args.obj_models):
        print(f"wrote {path}", file=sys.stderr)
    return 0


def _cmd_generate(args: argparse.Namespace) -> int:
    from .synth.generate import generate_dataset, parse_shard

    summary = generate_dataset(
        args.out, split=args.split, count=args.count, seed=args.seed, context=not args.no_context,
        workers=args.workers, shard=parse_shard(args.shard), scale=args.scale,
    )
    print(f"wrote {summary.written} frames ({summary.skipped} already complete) in {summary.seconds:.1f} s", file=sys.stderr)
    if args.preview:
        from pathlib import Path

        from .synth.preview import write_preview

        print(f"wrote {write_preview(Path(args.out) / 'camera' / args.split, args.preview)}", file=sys.stderr)
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    try:
        from viewer.serve import run_viewer  # viser loads only for this command
    except ModuleNotFoundError as exc:
        if exc.name not in ("viewer", "viser"):
            raise
        raise NocsError(f"the viewer is not installed ({exc.name} is missing): pip install -e . "
                        "in the project (with viser)") from None

    run_viewer(args.path, results_dir=args.results, gts_dir=args.gts, host=args.host, port=args.port)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from benchmarks import run_benchmark

    result = run_benchmark(args.name, quick=args.quick)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        from .io.atomic import atomic_write_text

        atomic_write_text(args.json, text + "\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nocs-studio",
        description="Category-level 6D object pose and size estimation (NOCS): "
        "evaluation, data, model and a browser-based debugger.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks for errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "eval",
        help="score a folder of per-image results pickles (mAP per class and mean)",
        description="Evaluate results_*.pkl files (public NOCS format) over the full threshold grids "
        "and print AP (percent) per class and mean.",
    )
    p.add_argument("results_dir", metavar="RESULTS_DIR", help="folder holding results_*.pkl")
    p.add_argument(
        "--protocol",
        choices=PROTOCOL_NAMES,
        default="exact",
        help="exact: oriented-box 3D IoU (default); fixed: axis-aligned IoU over the box corners; "
        "nocs2019: the public 2019 evaluation, quirks included",
    )
    p.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    p.add_argument("--plots", metavar="DIR", help="write AP curves (IoU, rotation, translation) as PNG")
    p.set_defaults(func=_cmd_eval)

    p = sub.add_parser(
        "gt-poses",
        help="fit GT poses from coord + depth and write GT pickles",
        description="Fit each instance's pose and size from its NOCS map (coord.png) and depth with "
        "the similarity fitter, as the public data derives CAMERA poses, and write GT pickles.",
    )
    p.add_argument("data_dir", metavar="DATA_DIR", help="a CAMERA or REAL275 split folder")
    p.add_argument("--out", metavar="DIR", required=True, help="folder for the GT pickles")
    p.add_argument("--seed", type=int, default=0, help="RANSAC seed (default 0)")
    p.add_argument(
        "--obj-models",
        metavar="DIR",
        help="obj_models folder for the box extents (default: found next to the data; else the fitted extents)",
    )
    p.set_defaults(func=_cmd_gt_poses)

    p = sub.add_parser(
        "generate",
        help="generate CAMERA-style training data: procedural objects resting on detected tables",
        description="Render procedural objects of the six categories and distractors into procedural "
        "tabletop RGB-D scenes and write them in the public CAMERA layout (camera/, gts/, obj_models/). "
        "Deterministic for a seed, resumable, shardable.",
    )
    p.add_argument("out", metavar="OUT", help="dataset root folder")
    p.add_argument("--split", choices=("train", "val", "test"), default="train", help="instance split (default train)")
    p.add_argument("--count", type=int, required=True, help="frames in the dataset (all shards together)")
    p.add_argument("--seed", type=int, default=0, help="decides every frame (default 0)")
    p.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    p.add_argument("--shard", default="0/1", metavar="I/N", help="make only the folders f with f %% N == I")
    p.add_argument("--no-context", action="store_true", help="non-context baseline: random floating poses")
    p.add_argument("--scale", type=float, default=1.0, help="image size relative to 640x480 (default 1)")
    p.add_argument("--preview", metavar="SHEET.png", help="also write a contact sheet of a few of the frames")
    p.set_defaults(func=_cmd_generate)

    p = sub.add_parser(
        "view",
        help="open RGB-D data, ground truth and results in the browser viewer",
        description="Serve the viser viewer for a NOCS dataset (CAMERA / REAL275 layout) or a generic "
        "RGB-D folder (color/ + depth/ or NAME_color.png + NAME_depth.png, with intrinsics.json or "
        "intrinsics.txt: fx fy cx cy; optional poses.txt), and print its URL.",
    )
    p.add_argument("path", metavar="PATH", help="dataset, split, scene folder or RGB-D folder")
    p.add_argument("--results", metavar="DIR", help="folder of results_*.pkl to show as detections")
    p.add_argument("--gts", metavar="DIR", help="gts folder of GT pickles (poses of the GT boxes)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080)")
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser(
        "bench",
        help="run a benchmark and print JSON (figure, baseline in the same run, ratio, machine)",
    )
    p.add_argument("name", metavar="NAME", help="benchmark name: fit, eval, view")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (for a smoke run)")
    p.add_argument("--json", metavar="FILE", help="also write the JSON to FILE")
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return args.func(args)
    except NocsError as exc:
        if args.debug:
            raise
        print(f"nocs-studio {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
