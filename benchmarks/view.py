"""``nocs-studio bench view``: how fast the viewer changes frames at 640x480.

Data: a 100-frame (quick: 20) REAL275-layout sequence of posed boxes at 640x480 with GT and
results pickles (``viewer.box_scene``), written to a temporary folder.

Figure: median ms from a frame change (``App.show_frame``) to the scene and panel updates being
queued for sending, for frames already in the cache. Baseline, in the same run: the same for the
first visit of a frame (decode PNGs, back-project, downsample, draw the panel bases, match and
score the detections). Also the first-frame time: from opening the 100-frame sequence to frame 0
shown (source detection, results loading and matching, server start, first frame). No browser
is connected, so the figure excludes the network and the browser's drawing.

``model``: the same cached frame change with detections from the model source (``--model``;
a random-weight ``cpu``-preset checkpoint at 640x480, 10 detections per frame with masks, NOCS
maps, NOCS shapes and fit inliers), after the background inference has cached every frame of
a 12-frame (quick: 6) sequence; ``model_inference_s`` is its seconds per frame (network + fits),
for scale only (random weights).
"""

from __future__ import annotations

import contextlib
import io
import statistics
import tempfile
import time
from pathlib import Path

from benchmarks import goal
from nocs_studio.geometry import REAL275_INTRINSICS

GOAL = {"ms": 150.0}


def _median_ms(times: list[float]) -> float:
    return 1000.0 * statistics.median(times)


def _model_run(folder: Path, *, frames: int) -> dict:
    """Cached frame changes with the model source, once it has computed every frame."""
    import torch

    from nocs_studio.model import build_model, save_checkpoint
    from viewer.app import App
    from viewer.box_scene import write_box_scene
    from viewer.model_predictions import ModelPredictions
    from nocs_studio.io.sources import open_source

    scene = write_box_scene(folder / "scene", frames=frames, intrinsics=REAL275_INTRINSICS)
    torch.manual_seed(0)
    checkpoint = folder / "random.pt"
    save_checkpoint(checkpoint, build_model("cpu", min_size=480, max_size=640, box_score_thresh=0.0))
    model = ModelPredictions(checkpoint, device="cpu", max_detections=10)
    with contextlib.redirect_stdout(io.StringIO()):
        app = App(open_source(scene.root, gts_dir=scene.gts_dir), model, port=0, cache_frames=frames, prefetch=0)
    try:
        inference = []
        for index in range(frames):
            app.show_frame(index)
            model.wait_idle(600)
            inference.append(model.state().last_frame_s)
        app.controls.layers["fit inliers"].value = True  # every 3D layer on
        cached = []
        for _ in range(3):
            for index in range(frames):
                app.show_frame(index)
                cached.append(app.last_update_s)
        detections = len(app.current.predictions.objects)
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            app.stop()
    return {"model_cached_frame_change_ms": round(_median_ms(cached), 2),
            "model_cached_max_ms": round(1000.0 * max(cached), 2),
            "model_inference_s": round(statistics.median(inference), 3),
            "model_frames": frames, "model_detections_per_frame": detections}


def run(*, quick: bool) -> dict:
    from viewer.app import App
    from viewer.box_scene import write_box_scene
    from viewer.predictions import ResultsPredictions
    from nocs_studio.io.sources import open_source

    frames = 20 if quick else 100
    with tempfile.TemporaryDirectory(prefix="nocs-bench-view-") as tmp:
        scene = write_box_scene(Path(tmp), frames=frames, intrinsics=REAL275_INTRINSICS)
        quiet = contextlib.redirect_stdout(io.StringIO())  # viser prints a banner
        with quiet:
            start = time.perf_counter()
            source = open_source(scene.root, gts_dir=scene.gts_dir)
            # No background prefetch: the baseline must time the first visits themselves.
            app = App(source, ResultsPredictions(scene.results_dir, source.frame_ids), port=0,
                      cache_frames=frames, prefetch=0)
            first_frame_s = time.perf_counter() - start
        try:
            uncached = []
            for index in range(1, frames):
                app.show_frame(index)
                uncached.append(app.last_update_s)
            cached = []
            for _ in range(2 if quick else 3):
                for index in range(frames):
                    app.show_frame(index)
                    cached.append(app.last_update_s)
            points = len(app.current.points)
        finally:
            with contextlib.redirect_stdout(io.StringIO()):
                app.stop()
        model = _model_run(Path(tmp), frames=6 if quick else 12)
    figure = _median_ms(cached)
    baseline = _median_ms(uncached)
    return {
        "figure": {"cached_frame_change_ms": round(figure, 2)},
        "baseline": {"uncached_frame_change_ms": round(baseline, 2)},
        "ratio": round(baseline / figure, 2),
        "goals": [goal("cached frame change", figure, at_most=GOAL["ms"], unit="ms"),
                  goal("cached frame change with model detections", model["model_cached_frame_change_ms"],
                       at_most=GOAL["ms"], unit="ms")],
        "first_frame_s": round(first_frame_s, 3),
        "frames": frames,
        "image": "640x480",
        "points_per_frame": points,
        "cached_max_ms": round(1000.0 * max(cached), 2),
        **model,
    }
