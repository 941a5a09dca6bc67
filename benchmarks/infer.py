"""``nocs-studio bench infer``: end-to-end frames per second (network + pose fitting) at 640x480.

The figure is the ``cpu`` preset's ``Predictor.predict`` on a 640x480 CAMERA-engine frame; the
baseline, measured in the same run on the same frame, is the network alone (``Predictor.detect``),
so the ratio is the cost of the fitting (and of reading the outputs back). The ``paper`` preset is
timed for reference. Uses the shipped checkpoint when the package has one, else random weights
(said in the JSON: random weights give ``box_detections_per_img`` garbage detections per frame,
which makes the fitting share pessimistic). Peak memory is the process's maximum resident set size
(after the cpu preset's runs, and again after the paper preset's).
"""

from __future__ import annotations

import resource
import sys
import tempfile
import time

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
        e2e_runs, net_runs = [], []
        for _ in range(2):
            e2e_runs.append(_seconds(lambda: cpu.predict(rgb, depth, k), repeat))
            net_runs.append(_seconds(lambda: cpu.detect([rgb], [depth]), repeat))
        by_threads[threads] = (min(e2e_runs), min(net_runs))
    torch.set_num_threads(default_threads)
    best = min(by_threads, key=lambda t: by_threads[t][0])
    e2e, network = by_threads[best]
    fit_ms = sum(d.fit.time_s for d in detections) * 1000
    peak_cpu = _peak_mib()

    paper, _ = _predictor("paper")
    paper_repeat = 1 if quick else 3
    paper_e2e = _seconds(lambda: paper.predict(rgb, depth, k), paper_repeat)
    paper_net = _seconds(lambda: paper.detect([rgb], [depth]), paper_repeat)
    return {
        "figure": {"frames_per_s": round(1 / e2e, 2), "ms_per_frame": round(1000 * e2e, 1),
                   "what": f"cpu preset end to end (network + fitting), 640x480, {weights}, {best} torch thread(s)"},
        "baseline": {"frames_per_s": round(1 / network, 2), "ms_per_frame": round(1000 * network, 1),
                     "what": "the same network alone on the same frame"},
        "ratio": round(e2e / network, 3),
        "goal": GOAL,
        "meets_goal": bool(1 / e2e >= GOAL["frames_per_s"]),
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
