"""``nocs-studio bench eval``: the evaluator over the full threshold grids.

Data: ``synthetic_results`` (seeded): 40 images with 1-6 objects each (random classes and poses,
mugs with random handle visibility), predictions = GT perturbed by up to 6 degrees, ~2 cm and ~5 %
size, 15 % misses, 0-2 false positives per image, random scores.

Figure: median seconds of ``evaluate`` on the 40 images with the default protocol (exact); also
each protocol, and 400 images (to show the time grows linearly). Baseline: the plain loop
statement of the 2019 protocol (``benchmarks/nocs2019_loop.py``) on the same 40 images, in the same
run; its curves are also compared with ``protocol="nocs2019"`` (largest difference reported).
"""

from __future__ import annotations

import numpy as np

from benchmarks import goal, median_seconds
from benchmarks.nocs2019_loop import evaluate_loop
from benchmarks.synthetic_results import synthetic_results
from nocs_studio.evaluate import PROTOCOLS, evaluate

GOAL = {"seconds_40_images": 0.3}
DEFAULT_PROTOCOL = "exact"


def _timings(results, *, repeat: int, warmup: int) -> dict[str, float | str]:
    out: dict[str, float | str] = {}
    for protocol in PROTOCOLS:
        try:
            seconds = median_seconds(lambda: evaluate(results, protocol=protocol), repeat=repeat, warmup=warmup)
            out[protocol] = round(seconds, 4)
        except ImportError as exc:   # the exact IoU's module missing from a partial checkout
            out[protocol] = f"unavailable: {exc}"
    return out


def run(*, quick: bool) -> dict:
    """Time the evaluator and its loop baseline; see the module docstring."""
    images_40 = synthetic_results(40, seed=2019)
    images_400 = synthetic_results(400, seed=2020)
    seconds_40 = _timings(images_40, repeat=3 if quick else 9, warmup=1 if quick else 2)
    seconds_400 = _timings(images_400, repeat=1 if quick else 3, warmup=1)
    baseline = median_seconds(lambda: evaluate_loop(images_40), repeat=1 if quick else 3, warmup=0)

    ours = evaluate(images_40, protocol="nocs2019")
    reference = evaluate_loop(images_40)
    max_diff = max(
        float(np.nanmax(np.abs(ours.iou_ap / 100 - reference["iou_ap"]))),
        float(np.nanmax(np.abs(ours.pose_ap / 100 - reference["pose_ap"]))),
    )
    figure_protocol = DEFAULT_PROTOCOL if isinstance(seconds_40[DEFAULT_PROTOCOL], float) else "nocs2019"
    figure = seconds_40[figure_protocol]
    return {
        "figure": {"seconds": figure, "what": f"evaluate(40 images, protocol={figure_protocol!r}), full grids"},
        "baseline": {
            "seconds": round(baseline, 4),
            "what": "plain loop 2019 protocol (benchmarks/nocs2019_loop.py), same 40 images",
        },
        "ratio": round(figure / baseline, 4),
        "speedup": round(baseline / figure, 1),
        "goals": [goal("evaluate, 40 images, exact protocol", figure, at_most=GOAL["seconds_40_images"], unit="s")],
        "seconds_40_images": seconds_40,
        "seconds_400_images": seconds_400,
        "nocs2019_vs_loop_max_abs_ap_difference": max_diff,
        "objects_40_images": {
            "gt": int(sum(len(r.gt_class_ids) for r in images_40)),
            "pred": int(sum(len(r.pred_class_ids) for r in images_40)),
        },
    }
