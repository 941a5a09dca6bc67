"""``nocs-studio bench generate``: CAMERA-style frames per second, the whole pipeline.

Work: ``generate_dataset`` of ``frames`` frames (train split, seed 0, default recipe: >= 5 visible
objects per frame, 640x480, shading with shadows, sensor noise) into a fresh temporary folder:
background rooms, plane detection, placement, raycasting, compositing, PNG/pickle/OBJ writing,
and, with several workers, their process start-up (each loads open3d and builds its shapes).

Figure: images per second with 2 workers, the median of ``REPEATS`` runs (each run's figure is
listed too). Baseline: the same frames with 1 worker, once, in the same process (the ratio is the
speed-up from the second core), after the 2-worker runs: those start their workers as a fresh
``nocs-studio generate`` does (``worker_start_method``). The datasets of both must be
byte-identical (the worker count must not change the data); the JSON says whether they are.
On a shared machine the wall-clock figures follow the load (reported); the CPU seconds per
image (this process, its threads and its worker processes) do not.
"""

from __future__ import annotations

import hashlib
import os
import resource
import tempfile
from pathlib import Path

from benchmarks import goal
from nocs_studio.io.meta import read_meta
from nocs_studio.synth.generate import generate_dataset, worker_start_method, worker_threads

GOAL = {"images_per_second_2_workers": 10.0}


def _digest(root: Path) -> str:
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _cpu_seconds() -> float:
    """CPU time of this process (all its threads) and of its finished child processes."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _timed_run(root: Path, *, frames: int, workers: int) -> tuple[float, float, int]:
    """(images per second, CPU seconds per image, fewest objects in a frame) of ``frames`` frames."""
    cpu = _cpu_seconds()
    summary = generate_dataset(root, split="train", count=frames, seed=0, workers=workers, progress=False)
    cpu = _cpu_seconds() - cpu
    if summary.written != frames:
        raise RuntimeError(f"wrote {summary.written} of {frames} frames")
    fewest = min(len(read_meta(path)) for path in (root / "camera" / "train").rglob("*_meta.txt"))
    return frames / summary.seconds, cpu / frames, fewest


REPEATS = 3
"""2-worker runs: on a shared machine one run's figure moves by +-5 %; the median of three less."""


def _median_run(runs: list[tuple[float, float, int]]) -> tuple[float, float, int]:
    """The run with the median images per second (its CPU seconds per image), and the fewest objects of all."""
    middle = sorted(runs)[len(runs) // 2]
    return middle[0], middle[1], min(r[2] for r in runs)


def run(*, quick: bool) -> dict:
    """Time generation with 1 and 2 workers; see the module docstring."""
    # whole folders of 10, an even count of them so that 2 workers get the same work; 100 frames
    # amortise what a long run pays once per worker (imports, building its first shapes)
    frames = 20 if quick else 100
    repeats = 1 if quick else REPEATS
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="nocs-bench-generate-") as tmp:
        # 2 workers first: like a `nocs-studio generate` process, this one has not loaded OpenCV
        # or open3d yet (a 2-worker run does not load them here), so its workers fork (start
        # with its imports) instead of spawning
        start_method = worker_start_method()
        twos = [_timed_run(Path(tmp) / f"two{i}", frames=frames, workers=2) for i in range(repeats)]
        # once: a second run in this process would find its rooms and shapes already built
        one, cpu_one, fewest_one = _timed_run(Path(tmp) / "one", frames=frames, workers=1)
        identical = _digest(Path(tmp) / "one") == _digest(Path(tmp) / "two0")
    two, cpu_two, fewest_two = _median_run(twos)
    return {
        "figure": {"images_per_second": round(two, 3), "what": f"generate {frames} frames 640x480, 2 workers (median of {repeats} runs)"},
        "baseline": {"images_per_second": round(one, 3), "what": f"the same {frames} frames, 1 worker"},
        "ratio": round(two / one, 3),
        "goals": [goal("images per second with 2 workers", two, at_least=GOAL["images_per_second_2_workers"])],
        "runs_images_per_second_2_workers": [round(r[0], 3) for r in twos],
        "frames": frames,
        "image_size": [640, 480],
        "fewest_objects_in_a_frame": min(fewest_one, fewest_two),
        "same_bytes_with_1_and_2_workers": identical,
        # each of the 2 workers raycasts, blurs and multiplies on this many threads (its share
        # of the cores: no oversubscription); the 1-worker run uses all of them
        "threads_per_worker": worker_threads(2),
        "worker_start": start_method,
        # CPU time does not depend on what else runs on the machine; 2 free cores would give
        # about 2 / cpu_seconds_per_image images per second
        "cpu_seconds_per_image": {"1_worker": round(cpu_one, 3), "2_workers": round(cpu_two, 3)},
        "load_average_1min": {"before": round(load_before, 2), "after": round(os.getloadavg()[0], 2)},
    }
