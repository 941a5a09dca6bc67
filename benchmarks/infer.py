"""``nocs-studio bench infer``: end-to-end frames per second (network + pose fitting) at 640x480.

The figure is the ``cpu`` preset's ``Predictor.predict`` on a 640x480 CAMERA-engine frame; the
baseline, measured in the same run on the same frame, is the network alone (``Predictor.detect``),
so the ratio is the cost of the fitting (and of reading the outputs back). The ``paper`` preset is
timed for reference. Uses the shipped checkpoint when the package has one, else random weights
(said in the JSON). Random weights give ``box_detections_per_img`` (20) garbage detections per
frame, every one running the mask and NOCS heads and a RANSAC that finds no consensus (the most
iterations): a pessimistic figure. ``at_object_count`` times the same frame with that test-time cap
set to the frame's number of objects, the count a trained network that finds each object once
returns; its fits still run on garbage NOCS maps, so it is pessimistic about the fitting alone.
Peak memory is the process's maximum resident set size (after the cpu preset's runs, and again
after the paper preset's).
"""

from __future__ import annotations

import resource
import sys
import tempfile
import time

from benchmarks import goal

GOAL = {"frames_per_s": 5.0}


def _frame():
    from nocs_studio.io.dataset import open_nocs_dataset
    from nocs_studio.synth.generate import generate_dataset

    with tempfile.TemporaryDirectory() as folder:
        generate_dataset(folder, split="test", count=1, seed=0, progress=False)
        return open_nocs_dataset(folder)[0]


def _predictor(preset: str):
    import torch

    from nocs_studio.model import build_model
    from nocs_studio.pipeline import Predictor, default_checkpoint

    shipped = default_checkpoint() if preset == "cpu" else None
    if shipped is not None:
        return Predictor.load(shipped, device="cpu"), f"shipped checkpoint {shipped.name}"
    torch.manual_seed(0)
    return Predictor(build_model(preset), device="cpu"), "random weights (no shipped checkpoint)"


def _seconds(fn, repeat: int) -> float:
    fn()  # warm-up (allocator, lazy imports)
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


def _peak_mib() -> float:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux, bytes on macOS
    return round(peak / (2**20 if sys.platform == "darwin" else 1024), 1)


def _timed_pair(predictor, rgb, depth, k, repeat: int) -> tuple[float, float]:
    """(end to end, network alone) seconds; interleaved, each one's better median of two."""
    e2e_runs, net_runs = [], []
    for _ in range(2):
        e2e_runs.append(_seconds(lambda: predictor.predict(rgb, depth, k), repeat))
        net_runs.append(_seconds(lambda: predictor.detect([rgb], [depth]), repeat))
    return min(e2e_runs), min(net_runs)


def _at_object_count(predictor, frame, repeat: int) -> dict:
    """The figure with the test-time detection cap at the frame's object count (then restored)."""
    heads = predictor.model.roi_heads
    count = len(frame.gt.objects()) if frame.gt is not None else 6
    cap = heads.detections_per_img
    heads.detections_per_img = count
    try:
        detections = predictor.predict(frame.rgb, frame.depth_m, frame.intrinsics)
        e2e, network = _timed_pair(predictor, frame.rgb, frame.depth_m, frame.intrinsics, repeat)
    finally:
        heads.detections_per_img = cap
    return {"frames_per_s": round(1 / e2e, 2), "ms_per_frame": round(1000 * e2e, 1),
            "network_ms": round(1000 * network, 1), "detections_per_frame": len(detections),
            "fit_ms_per_frame": round(1000 * sum(d.fit.time_s for d in detections), 1),
            "meets_goal": bool(1 / e2e >= GOAL["frames_per_s"]),
            "what": f"the figure with box_detections_per_img set to the frame's {count} objects at test time"}


def run(*, quick: bool) -> dict:
    import torch

    frame = _frame()
    repeat = 3 if quick else 15
    cpu, weights = _predictor("cpu")
    rgb, depth, k = frame.rgb, frame.depth_m, frame.intrinsics
    detections = cpu.predict(rgb, depth, k)
    default_threads = torch.get_num_threads()
    by_threads = {}
    # 1 thread and all cores: on a shared 2-core machine two threads stall each other under load.
    # Figure and baseline are interleaved, keeping each one's better median, so that load from
    # other processes hits both alike.
    for threads in sorted({1, default_threads}):
        torch.set_num_threads(threads)
        by_threads[threads] = _timed_pair(cpu, rgb, depth, k, repeat)
    best = min(by_threads, key=lambda t: by_threads[t][0])
    torch.set_num_threads(best)
    realistic = _at_object_count(cpu, frame, repeat) if weights.startswith("random") else None
    torch.set_num_threads(default_threads)
    e2e, network = by_threads[best]
    fit_ms = sum(d.fit.time_s for d in detections) * 1000
    peak_cpu = _peak_mib()

    paper, _ = _predictor("paper")
    paper_repeat = 1 if quick else 3
    paper_e2e = _seconds(lambda: paper.predict(rgb, depth, k), paper_repeat)
    paper_net = _seconds(lambda: paper.detect([rgb], [depth]), paper_repeat)
    result = {
        "figure": {"frames_per_s": round(1 / e2e, 2), "ms_per_frame": round(1000 * e2e, 1),
                   "what": f"cpu preset end to end (network + fitting), 640x480, {weights}, {best} torch thread(s)"},
        "baseline": {"frames_per_s": round(1 / network, 2), "ms_per_frame": round(1000 * network, 1),
                     "what": "the same network alone on the same frame"},
        "ratio": round(e2e / network, 3),
        "goals": [goal("cpu preset end to end at 640x480", 1 / e2e, at_least=GOAL["frames_per_s"], unit="frames/s")],
        "weights": weights,
        "ms_per_frame_by_threads": {str(t): {"end_to_end": round(1000 * a, 1), "network": round(1000 * b, 1)}
                                    for t, (a, b) in by_threads.items()},
        "detections_per_frame": len(detections),
        "fitted_per_frame": sum(d.pose is not None for d in detections),
        "fit_ms_per_frame": round(fit_ms, 1),
        "peak_memory_mib": peak_cpu,
        "paper_preset": {"frames_per_s": round(1 / paper_e2e, 3), "ms_per_frame": round(1000 * paper_e2e, 1),
                         "network_ms": round(1000 * paper_net, 1), "weights": "random weights",
                         "peak_memory_mib_with_it": _peak_mib()},
        "torch_threads_default": default_threads,
        "repeat": repeat,
    }
    if realistic is not None:
        result["detections_note"] = (f"random weights: {len(detections)} garbage detections per frame (the "
                                     "box_detections_per_img cap), far more than the frame's objects")
        result["at_object_count"] = realistic
    return result
