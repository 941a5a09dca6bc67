"""``nocs-studio bench view``: how fast the viewer changes frames at 640x480.

Data: a 100-frame (quick: 20) REAL275-layout sequence of posed boxes at 640x480 with GT and
results pickles (``viewer.box_scene``), written to a temporary folder.

Figure: median ms from a frame change (``App.show_frame``) to the scene and panel updates being
queued for sending, for frames already in the cache. Baseline, in the same run: the same for the
first visit of a frame (decode PNGs, back-project, downsample, draw the panel bases, match and
score the detections). Also the first-frame time: from opening the 100-frame sequence to frame 0
shown (source detection, results loading and matching, server start, first frame). No browser
is connected, so the figure excludes the network and the browser's drawing.
"""

from __future__ import annotations

import contextlib
import io
import statistics
import tempfile
import time
from pathlib import Path

from nocs_studio.geometry import REAL275_INTRINSICS

GOAL = {"ms": 150.0}


def _median_ms(times: list[float]) -> float:
    return 1000.0 * statistics.median(times)


def run(*, quick: bool) -> dict:
    from viewer.app import App
    from viewer.box_scene import write_box_scene
    from viewer.predictions import ResultsPredictions
    from viewer.sources import open_source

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
    figure = _median_ms(cached)
    baseline = _median_ms(uncached)
    return {
        "figure": {"cached_frame_change_ms": round(figure, 2)},
        "baseline": {"uncached_frame_change_ms": round(baseline, 2)},
        "ratio": round(baseline / figure, 2),
        "goal": {"cached_frame_change_ms_max": GOAL["ms"]},
        "meets_goal": figure <= GOAL["ms"],
        "first_frame_s": round(first_frame_s, 3),
        "frames": frames,
        "image": "640x480",
        "points_per_frame": points,
        "cached_max_ms": round(1000.0 * max(cached), 2),
    }
