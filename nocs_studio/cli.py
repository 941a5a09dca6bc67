"""The ``nocs-studio`` command line: thin subcommands that parse, call the library and print.

Errors caused by the input (``NocsError``) are printed as one line on stderr with exit code 2;
``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from collections.abc import Sequence

from . import __version__
from .errors import NocsError

PROTOCOL_NAMES = ("exact", "fixed", "nocs2019")


def _cmd_eval(args: argparse.Namespace) -> int:
    from .io.atomic import atomic_write_text
    from .io.results import load_results_dir

    results = load_results_dir(args.results_dir)   # bad input is reported before heavy imports
    from .evaluate import evaluate

    from .evaluate.detection_2d import evaluate_2d

    report = evaluate(results, protocol=args.protocol)
    report_2d = evaluate_2d(results)
    print(report.format_table())
    if report_2d.num_images:
        print()
        print(report_2d.format_table())
    if args.json:
        document = report.to_dict()
        document["detection_2d"] = report_2d.to_dict() if report_2d.num_images else None
        atomic_write_text(args.json, json.dumps(document, indent=2) + "\n")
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


def _cmd_check(args: argparse.Namespace) -> int:
    from .io.atomic import atomic_write_text
    from .io.dataset import find_gts_dir
    from .synth.consistency import check_consistency

    gts = args.gts if args.gts is not None else find_gts_dir(args.data)
    if gts is None:
        raise NocsError(f"{args.data}: no gts folder next to the data; give --gts DIR")
    summary = check_consistency(args.data, gts, seed=args.seed, progress=True).summary()
    text = json.dumps(summary, indent=2)
    print(text)
    if args.json:
        atomic_write_text(args.json, text + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    if not summary["agrees"]:
        def median(key: str) -> str:  # None: more than half the objects give no fit
            value = summary[key]["median"]
            return "none" if value is None else f"{value:.2f}"

        print(f"the files disagree with the GT: median rotation {median('rotation_deg')} deg, "
              f"translation {median('translation_mm')} mm "
              f"({summary['unfitted_objects']} of {summary['objects']} objects give no fit)", file=sys.stderr)
        return 1
    return 0


def _cmd_generate(args: argparse.Namespace) -> int:
    from .synth.generate import generate_dataset, parse_shard

    if args.sequence:
        return _generate_sequences(args, parse_shard(args.shard))
    stray = [flag for flag, value in (("--frames", args.frames != 60), ("--objects", args.objects is not None),
                                      ("--no-noise", args.no_noise)) if value]
    if stray:
        raise NocsError(f"{', '.join(stray)} only apply with --sequence")
    from .synth.compose import FrameRecipe

    summary = generate_dataset(
        args.out, split=args.split, count=args.count, seed=args.seed, context=not args.no_context,
        workers=args.workers, shard=parse_shard(args.shard), scale=args.scale, meshes=args.meshes,
        backgrounds=args.backgrounds,
        recipe=FrameRecipe() if args.folders_per_room is None else FrameRecipe(folders_per_room=args.folders_per_room),
    )
    print(f"wrote {summary.written} frames ({summary.skipped} already complete) in {summary.seconds:.1f} s", file=sys.stderr)
    if args.preview:
        from pathlib import Path

        from .synth.preview import write_preview

        print(f"wrote {write_preview(Path(args.out) / 'camera' / args.split, args.preview)}", file=sys.stderr)
    return 0


def _generate_sequences(args: argparse.Namespace, shard: tuple[int, int]) -> int:
    from .synth.sequence import SequenceSettings, generate_sequences

    unused = [flag for flag, value in (("--no-context", args.no_context), ("--backgrounds", args.backgrounds),
                                       ("--folders-per-room", args.folders_per_room is not None)) if value]
    if unused:
        raise NocsError(f"--sequence makes procedural scenes and does not take {', '.join(unused)}")
    settings = SequenceSettings(frames=args.frames, num_objects=args.objects, noise=not args.no_noise, scale=args.scale,
                                meshes=args.meshes)
    summary = generate_sequences(args.out, split=args.split, count=args.count, seed=args.seed, settings=settings,
                                 workers=args.workers, shard=shard)
    print(f"wrote {summary.written} frames ({summary.skipped} already complete) in {summary.seconds:.1f} s", file=sys.stderr)
    if args.preview:
        from pathlib import Path

        from .synth.preview import write_preview

        print(f"wrote {write_preview(Path(args.out) / 'real' / args.split, args.preview)}", file=sys.stderr)
    return 0


def _import_run_viewer():
    try:
        from viewer.serve import run_viewer  # viser loads only for the commands that serve
    except ModuleNotFoundError as exc:
        if exc.name not in ("viewer", "viser"):
            raise
        raise NocsError(f"the viewer is not installed ({exc.name} is missing): pip install -e . "
                        "in the project (with viser)") from None
    return run_viewer


def _cmd_view(args: argparse.Namespace) -> int:
    run_viewer = _import_run_viewer()
    if args.no_model and args.model is not None:
        raise NocsError("give --model or --no-model, not both")
    model, note = args.model, None
    if model is None and args.results is None and not args.no_model:
        from .pipeline import default_checkpoint

        model = default_checkpoint()  # the shipped checkpoint, when the package has one
        if model is not None:
            note = f"model: {model} (the shipped checkpoint; --no-model to show the data only)"
    run_viewer(args.path, results_dir=args.results, model=model, device=args.device, gts_dir=args.gts,
               host=args.host, port=args.port, model_note=note)
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .errors import DataError
    from .pipeline import SHIPPED_CHECKPOINT, default_checkpoint

    run_viewer = _import_run_viewer()  # before the build: a missing viewer should not cost a minute first
    if args.model is not None:
        model = Path(args.model)
        if not model.is_file():
            raise DataError(model, "checkpoint not found" if not model.exists() else "is not a file")
    else:
        model = default_checkpoint()
        if model is None:
            raise NocsError(f"no model checkpoint: the shipped one ({SHIPPED_CHECKPOINT}) is not installed; "
                            "give one with --model CKPT")
    from .demo import demo_sequence

    folder = demo_sequence(args.cache, frames=args.frames, progress=True)  # built once, then cached
    print(f"demo sequence: {folder}\nmodel: {model}", file=sys.stderr)
    run_viewer(folder, model=model, device=args.device, host=args.host, port=args.port)
    return 0


def _cmd_predict(args: argparse.Namespace) -> int:
    from .predict_dataset import predict_dataset

    if args.threads is not None:
        if args.threads < 1:
            raise NocsError(f"--threads must be at least 1, got {args.threads}")
        import torch

        torch.set_num_threads(args.threads)
    summary = predict_dataset(
        args.data, args.out, method=args.method, checkpoint=args.model, gts_dir=args.gts,
        limit=args.limit, device=args.device, batch_size=args.batch_size, gt_masks=args.gt_masks, seed=args.seed,
        write_json=not args.no_json, overlays=args.overlays,
    )
    parts = []
    if summary.pickles:
        parts.append(f"{summary.pickles} results pickles to {summary.out_dir} (score them: nocs-studio eval {summary.out_dir})")
    if summary.json_dir is not None:
        parts.append(f"the detections of {summary.frames} frames to {summary.json_dir}")
    if not summary.pickles:
        parts.append("no results pickles (no ground truth: a NOCS dataset's gts folder, or boxes.json in an RGB-D folder)")
    print(f"wrote {' and '.join(parts)}; {summary.detections} detections posed, {summary.failed_fits} failed pose fits"
          + (" (in the JSON only)" if summary.failed_fits and summary.json_dir else ""), file=sys.stderr)
    return 0


RUN_DEFINING_TRAIN_OPTIONS = (("--preset", "preset"), ("--config", "config"), ("--camera", "camera"), ("--real", "real"),
                              ("--coco", "coco"), ("--val", "val"), ("--val-every", "val_every"),
                              ("--val-frames", "val_frames"), ("--batch-size", "batch_size"), ("--seed", "seed"),
                              ("--init-weights", "init_weights"))
"""``train`` options that decide the run: with ``--resume`` they must agree with the checkpoint's config
(``--until``, ``--device``, ``--threads``, ``--workers`` and the checkpoint and log intervals may change)."""


def _cmd_train(args: argparse.Namespace) -> int:
    import os

    from .train.config import SourceSpec, train_config

    changes: dict = {}
    sources = [SourceSpec(path, kind=kind, nocs=kind != "coco")
               for kind in ("camera", "real", "coco") for path in getattr(args, kind) or ()]
    if sources:
        changes["sources"] = sources
    for name in ("val", "seed", "batch_size", "checkpoint_every", "val_every", "val_frames", "log_every", "workers",
                 "init_weights"):
        if getattr(args, name) is not None:
            changes[name] = getattr(args, name)
    # On --resume the checkpoint's config continues; options given are checked against it there.
    given = [name for _, name in RUN_DEFINING_TRAIN_OPTIONS if getattr(args, name) not in (None, [])]
    config = None
    if not args.resume or given:
        try:
            config = train_config(args.preset or "cpu", file=args.config, **changes)
        except ValueError as exc:
            raise NocsError(str(exc)) from None
    threads = args.threads
    if threads is None:  # all cores, shared by the processes torchrun starts on this machine
        threads = max(1, (os.cpu_count() or 1) // int(os.environ.get("LOCAL_WORLD_SIZE", "1")))
    from .train.loop import train

    result = train(config, args.out, resume=args.resume or False, until_step=args.until, device=args.device,
                   threads=threads)
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"trained to step {result.step}; checkpoint {result.checkpoint}; log {result.log}", file=sys.stderr)
    return 0


def _cmd_annotate(args: argparse.Namespace) -> int:
    if getattr(args, "serve", False):
        from viewer.annotation_serve import run_annotate_serve  # viser loads only for the browser UI

        return run_annotate_serve(args)
    from annotate.cli_command import run_annotate_command  # the engine (open3d) loads only for this command

    return run_annotate_command(args)


def _cmd_bench(args: argparse.Namespace) -> int:
    from benchmarks import run_benchmark

    from benchmarks import goals_summary

    result = run_benchmark(args.name, quick=args.quick)
    text = json.dumps(result, indent=2)
    print(text)
    print(goals_summary(result), file=sys.stderr)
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
        "check",
        help="re-fit GT poses from a dataset's files and compare them with its GT pickles",
        description="Fit every GT object's pose from its coord.png + depth.png inside mask.png (all read "
        "through the project's reader) and compare it with the GT pickle: medians and 90th percentiles of the "
        "rotation, translation and scale errors as JSON. Exit code 1 when the medians exceed 1 deg or 5 mm "
        "(the NOCS maps, masks, depth, intrinsics and poses do not agree).",
    )
    p.add_argument("data", metavar="DATA", help="dataset root, split or frame folder (CAMERA or REAL275 layout)")
    p.add_argument("--gts", metavar="DIR", help="GT pickles (default: the gts folder next to the data)")
    p.add_argument("--seed", type=int, default=0, help="RANSAC seed (default 0)")
    p.add_argument("--json", metavar="FILE", help="also write the JSON to FILE")
    p.set_defaults(func=_cmd_check)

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
    p.add_argument("--shard", default="0/1", metavar="I/N", help="make only the rooms r with r %% N == I (their folders; with --backgrounds the folders f with f %% N == I)")
    p.add_argument("--no-context", action="store_true", help="non-context baseline: random floating poses")
    p.add_argument("--scale", type=float, default=1.0, help="image size relative to 640x480 (default 1)")
    p.add_argument("--folders-per-room", type=int, metavar="K",
                   help="procedural backgrounds: K consecutive folders of 10 frames share a room and view (default 5; "
                   "1 gives the most variety, larger is faster)")
    p.add_argument("--preview", metavar="SHEET.png", help="also write a contact sheet of a few of the frames")
    p.add_argument("--meshes", metavar="DIR",
                   help="draw the classes found in DIR from its meshes: OBJ/PLY/GLB files in folders named "
                   "after their class (y up, metres), or the public obj_models layout (ShapeNet synsets, real_*)")
    p.add_argument("--backgrounds", metavar="DIR",
                   help="real RGB-D backgrounds instead of procedural rooms: NAME_color.png + NAME_depth.png (uint16 mm) "
                   "with intrinsics.json/.txt, or NOCS data such as real/test/scene_1 (the paper's setting)")
    p.add_argument("--sequence", action="store_true",
                   help="RGB-D sequences in the REAL275 layout instead: COUNT static tabletop scenes "
                   "(real/SPLIT/scene_N/ with poses.txt, gts/, obj_models/real_SPLIT/) filmed by a hand-held camera")
    p.add_argument("--frames", type=int, default=60, help="with --sequence: frames per scene, 2..300 (default 60)")
    p.add_argument("--objects", type=int, default=None, help="with --sequence: category objects per scene, 1..8 (default 4-8)")
    p.add_argument("--no-noise", action="store_true", help="with --sequence: clean depth and colour (no sensor noise)")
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
    p.add_argument("--model", metavar="CKPT", help="checkpoint to run on the frames (in the background, cached "
                   "per frame; default: the shipped checkpoint, when installed and no --results is given); "
                   "the UI offers the checkpoints next to it and in a models/ folder there")
    p.add_argument("--no-model", action="store_true", help="do not run the shipped checkpoint: data and GT only")
    p.add_argument("--device", default="auto", help="with a model: torch device (default auto: CUDA when available)")
    p.add_argument("--gts", metavar="DIR", help="gts folder of GT pickles (poses of the GT boxes)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080)")
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser(
        "demo",
        help="open the viewer on a generated demo sequence with the shipped model (works offline)",
        description="Build a small tabletop RGB-D sequence with the CAMERA engine (once: it is cached), run the "
        "shipped checkpoint (or --model) on it in the background and serve the viewer; prints the URL.",
    )
    p.add_argument("--model", metavar="CKPT", help="checkpoint to run (default: the shipped nocs_cpu.pt)")
    p.add_argument("--cache", metavar="DIR", help="cache folder (default: $NOCS_STUDIO_CACHE, else "
                   "$XDG_CACHE_HOME/nocs-studio, else ~/.cache/nocs-studio)")
    from .demo import DEMO_FRAMES  # constants only: nothing heavy

    p.add_argument("--frames", type=int, default=DEMO_FRAMES, metavar="N",
                   help=f"frames in the demo sequence, 2..300 (default {DEMO_FRAMES})")
    p.add_argument("--device", default="auto", help="torch device (default auto: CUDA when available)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080)")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser(
        "predict",
        help="run the model (or a baseline) over a dataset or RGB-D folder: JSON per frame, results pickles for eval",
        description="Detect objects and fit their poses in every frame of what `view` opens (a NOCS dataset in the "
        "CAMERA / REAL275 layout, or an RGB-D folder: color/ + depth/ + intrinsics.json). Writes "
        "OUT/detections/<frame>.json (class, score, 2D box, mask as COCO RLE, pose, size, fit status; see the README) "
        "and, for frames with ground truth (the data's gts folder, or an RGB-D folder's boxes.json of 2D boxes), "
        "one results_*.pkl per frame in the public format so that `nocs-studio eval OUT` scores them.",
    )
    p.add_argument("data", metavar="DATA", help="dataset root, split, scene or frame folder, or an RGB-D folder")
    p.add_argument("--model", metavar="CKPT", help="model checkpoint for nocs and icp-baseline (default: the shipped one)")
    p.add_argument("--no-json", action="store_true", help="do not write OUT/detections/*.json (results pickles only)")
    p.add_argument("--overlays", action="store_true", help="also write OUT/overlays/<frame>.jpg: detections at score "
                   ">= 0.5 (2D box, projected 3D box, label) on the colour image, GT 2D boxes in white")
    p.add_argument("--out", metavar="DIR", required=True, help="folder for the results pickles")
    p.add_argument("--method", choices=("nocs", "icp-baseline", "oracle"), default="nocs",
                   help="nocs: network + NOCS fitter (default); icp-baseline: network masks + ICP of the depth to a "
                   "random model of the class; oracle: GT masks + GT NOCS maps through the fitter (its ceiling)")
    p.add_argument("--limit", type=int, metavar="N", help="only the first N frames")
    p.add_argument("--gts", metavar="DIR", help="GT pickles (default: the gts folder next to the data)")
    p.add_argument("--device", default="auto", help="torch device: auto (CUDA when available), cpu, cuda:0...")
    p.add_argument("--threads", type=int, help="torch CPU threads (default: torch's choice)")
    p.add_argument("--batch-size", type=int, default=1, help="frames per network call (default 1; more on a GPU)")
    p.add_argument("--gt-masks", action="store_true",
                   help="with icp-baseline: ICP on the GT masks instead of the network's (its ceiling; no --model)")
    p.add_argument("--seed", type=int, default=0, help="RANSAC / ICP seed (default 0)")
    p.set_defaults(func=_cmd_predict)

    p = sub.add_parser(
        "train",
        help="train the NOCS R-CNN (presets cpu / paper, config file, resume, torchrun for DDP)",
        description="Train on NOCS-layout datasets mixed by weight (default CAMERA:REAL:COCO = 3:1:1 over the kinds "
        "given), with the paper's augmentation, SGD and staged schedule; JSONL log, periodic validation mAP, "
        "atomic checkpoints, exact --resume. Multi-GPU / multi-node: start it with torchrun.",
    )
    p.add_argument("--out", metavar="DIR", required=True, help="run folder: checkpoint.pt, model.pt, train_log.jsonl")
    p.add_argument("--preset", choices=("cpu", "cpu-pretrained", "paper"),
                   help="model preset and its schedule (default cpu; cpu-pretrained: an ImageNet EfficientNet-Lite0 body)")
    p.add_argument("--config", metavar="FILE", help="JSON or TOML file of training settings (over the preset)")
    p.add_argument("--camera", action="append", metavar="PATH", help="CAMERA-style data (repeatable)")
    p.add_argument("--real", action="append", metavar="PATH", help="REAL data (repeatable)")
    p.add_argument("--coco", action="append", metavar="PATH",
                   help="masks-only data, no NOCS loss (repeatable): a COCO instances .json (images beside it or "
                   "in COCO's ROOT/SPLIT layout; bottle, bowl, cup->mug, laptop) or a NOCS-layout folder")
    p.add_argument("--val", metavar="PATH", help="validation data with GT poses (mAP logged every --val-every steps)")
    p.add_argument("--val-every", type=int, help="steps between validations")
    p.add_argument("--val-frames", type=int, help="validation frames")
    p.add_argument("--batch-size", type=int, help="images per step and process")
    p.add_argument("--seed", type=int, help="initial weights, samples and augmentation")
    p.add_argument("--checkpoint-every", type=int, help="steps between checkpoints")
    p.add_argument("--log-every", type=int, help="steps between log lines")
    p.add_argument("--workers", type=int, help="data loader processes (default 0)")
    p.add_argument("--init-weights", metavar="FILE", help="start from these weights: a checkpoint of the same preset, "
                   "or torchvision's maskrcnn_resnet50_fpn_coco / resnet50 .pth files (paper preset; matching tensors)")
    p.add_argument("--resume", action="store_true", help="continue exactly from OUT/checkpoint.pt")
    p.add_argument("--until", type=int, metavar="STEP", help="stop after STEP steps in total (train in chunks)")
    p.add_argument("--device", default="auto", help="auto (CUDA when available), cpu, cuda...")
    p.add_argument("--threads", type=int, help="torch CPU threads (default: all cores, split between local processes)")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser(
        "annotate",
        help="annotate a sequence: reconstruct, add objects by clicks, export labels (--serve: in the browser)",
        description="Open an RGB-D sequence (a REAL275 frame folder, or an RGB-D folder: color/ + depth/ + "
        "intrinsics.json, camera tracked unless it has poses.txt) or one frame of it (--frame) and its annotation "
        "project: reconstruct it once (the project keeps the trajectory), optionally add an object from a click "
        "(box, then ICP of its scan or the class template), print the project state as JSON, and optionally "
        "export the labels in the REAL275 layout (masks and NOCS maps rendered for every frame).",
    )
    p.add_argument("sequence", metavar="SEQ", help="a frame folder (real/test/scene_1) or an RGB-D folder")
    p.add_argument("--frame", metavar="NAME",
                   help="label only this frame (its name, e.g. 000003, or index) as its own scene: world = its "
                   "camera, no tracking; project default SEQ_annotation/frame_NAME")
    p.add_argument("--project", metavar="DIR", help="project folder (default: SEQ_annotation beside SEQ)")
    p.add_argument("--track", action="store_true", help="track the camera even if the sequence has poses")
    p.add_argument("--click", nargs=4, metavar=("FRAME", "U", "V", "CLASS"),
                   help="add the object under pixel (U, V) of frame FRAME (an index or a frame name); "
                   "CLASS: a name or id")
    p.add_argument("--mesh", metavar="FILE", help="with --click: the object's scan (metres; mm / cm are detected)")
    p.add_argument("--name", default="", help="with --click: the instance name")
    p.add_argument("--review", action="store_true",
                   help="measure the labels against every frame's depth and store the quality flags")
    p.add_argument("--export", metavar="DIR", help="export the labels in the REAL275 layout to DIR (replaced whole)")
    p.add_argument("--bop", action="store_true", help="with --export: also write BOP scene_gt/scene_camera/masks")
    p.add_argument("--split", default="test", help="with --export: the REAL split name (default test)")
    p.add_argument("--rebuild-journal", action="store_true",
                   help="rebuild the damaged or missing journal of --project from its labels (the damaged one is kept "
                   "beside it), then exit; the project opens read-only until then")
    p.add_argument("--serve", action="store_true", help="annotate in the browser (the viewer's annotation mode)")
    p.add_argument("--host", default="127.0.0.1", help="with --serve: interface to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="with --serve: port (default 8080)")
    p.add_argument("--model", metavar="CKPT", help="with --serve: checkpoint for 'Propose from model' and retraining")
    p.set_defaults(func=_cmd_annotate)

    from benchmarks import BENCHMARKS, describe  # names and docstrings: nothing heavy is imported

    listing = "\n".join(f"  {name:<9} {describe(name)}" for name in BENCHMARKS)
    p = sub.add_parser(
        "bench",
        help="run a benchmark and print JSON (figure, baseline in the same run, ratio, goals met, machine)",
        description=textwrap.fill("Run one benchmark and print its JSON: the figure, the baseline measured in the same "
                                  "run, their ratio, each goal with its value and whether it is met (also summarised "
                                  "on stderr), the machine and the library versions.", 100),
        epilog=f"benchmarks:\n{listing}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("name", metavar="NAME", choices=BENCHMARKS, help=f"one of: {', '.join(BENCHMARKS)} (see below)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (for a smoke run)")
    p.add_argument("--json", metavar="FILE", help="also write the JSON to FILE")
    p.set_defaults(func=_cmd_bench)
    return parser


def _os_error_text(exc: OSError) -> str:
    """``PATH: problem`` of an ``OSError`` (both paths of a failed rename)."""
    problem = exc.strerror or str(exc) or type(exc).__name__
    paths = [p for p in (exc.filename, exc.filename2) if p is not None]
    if not paths:
        return problem
    return f"{' -> '.join(str(p) for p in paths)}: {problem}"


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
    except OSError as exc:  # a path that cannot be read or written: name it, in one line
        if args.debug:
            raise
        print(f"nocs-studio {args.command}: error: {_os_error_text(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
