"""``nocs-studio generate``: a CAMERA-style dataset, deterministic, sharded, resumable.

Every frame is a pure function of (seed, split, frame index): frame folders (10 frames each)
come in groups of ``FrameRecipe.folders_per_room`` that share one procedural room seeded by the
group (each process renders a room once and keeps it for the group's folders), and each frame
draws its objects from its own stream. So shards never collide and give the same bytes as a
single run: a shard takes whole rooms (room ``r`` with ``r % n == i``: no two machines render the
same room), or with real backgrounds the folders ``f`` with ``f % n == i``. A rerun skips
complete frames and rewrites partial ones. The settings of a
dataset are recorded in ``camera/<split>/generate.json``; a rerun with other settings (another
seed) stops with an error instead of mixing two datasets.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, replace
from functools import lru_cache
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from ..errors import DataError, NocsError
from ..geometry import CAMERA_INTRINSICS, Intrinsics
from ..io.atomic import atomic_write_text, deferred_sync
from ..io.meta import MetaLine, write_meta
from .background import Background
from .compose import FrameRecipe, compose_frame
from .photos import photos_digest
from .placement import SupportPlane, detect_support_plane
from .raycasting import set_ray_threads
from .real_backgrounds import open_background_folder
from .scenes import sample_tabletop
from .shapes import SPLITS
from .shapes.catalog import SHAPE_STREAM
from .shapes.importer import open_mesh_library
from .writer import FRAMES_PER_FOLDER, frame_files, frame_is_complete, frame_meta_lines, write_frame_data

CONFIG_NAME = "generate.json"
FORMAT_VERSION = 5
"""Bumped whenever the same seed and settings give other frames (2: tiled room meshes move
placements; 3: a procedural room serves ``folders_per_room`` folders; 4: objects' shadow rays
on 2x2 blocks, the background's per light, sensor noise from a normal quantile table; the
labels stay those of format 3; 5: distractors shaped like real clutter and more of them,
photographs on labels, boxes, screens, posters and room surfaces, depth holes on dark and
glossy surfaces and the sensor's occlusion bands)."""
_BACKGROUND, _FRAME, _FALLBACK = 0, 1, 2  # random stream tags


@dataclass(frozen=True)
class GenerateSummary:
    """What a run did: frames written, frames already complete (skipped), wall time."""

    written: int
    skipped: int
    seconds: float


def parse_shard(text: str) -> tuple[int, int]:
    """``"i/n"`` -> (i, n) with 0 <= i < n; NocsError otherwise."""
    try:
        index, count = (int(part) for part in text.split("/"))
    except ValueError:
        raise NocsError(f"--shard must look like i/n (e.g. 0/4), got {text!r}") from None
    if count < 1 or not 0 <= index < count:
        raise NocsError(f"--shard {text}: need 0 <= i < n")
    return index, count


_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def worker_threads(workers: int) -> int:
    """Threads each of ``workers`` processes may use: its share of this process's cores (at least 1)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, cores // workers)


@contextmanager
def _thread_environment(threads: int) -> Iterator[None]:
    """Processes started inside the block see ``threads`` in the thread variables that OpenMP and
    BLAS read once, when they load (after that no call can change them); restored after."""
    saved = {name: os.environ.get(name) for name in _THREAD_VARIABLES}
    os.environ.update({name: str(threads) for name in _THREAD_VARIABLES})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _start_worker(threads: int) -> None:
    """A worker process's start: raycasts, OpenCV and BLAS on ``threads`` threads (its share of the cores)."""
    import cv2
    from threadpoolctl import threadpool_limits

    set_ray_threads(threads)
    cv2.setNumThreads(threads)
    # a forked worker inherits the BLAS that its parent loaded for every core (the thread
    # variables are read only at load); outside a with-block the limit lasts
    threadpool_limits(limits=threads, user_api="blas")


_FORK_UNSAFE = ("cv2", "open3d", "torch")
"""Libraries with thread pools of their own that a forked worker may inherit in a state it
cannot use: a child forked after OpenCV ran a parallel blur hangs in its next OpenCV call."""


def worker_start_method() -> str:
    """How ``run_jobs`` starts its workers: ``fork`` while this process has not loaded OpenCV,
    open3d or torch (``_FORK_UNSAFE``), else ``spawn``.

    A forked worker starts with its parent's imports (numpy, scipy, trimesh, the engine: about
    1.2 s of each worker's start-up, a tenth of a 100-frame run on 2 workers) instead of
    importing them again, and loads the libraries above itself. A process that has loaded one
    of those (a test session, a notebook that rendered) spawns fresh workers instead.
    """
    from multiprocessing import get_all_start_methods

    if any(name in sys.modules for name in _FORK_UNSAFE) or "fork" not in get_all_start_methods():
        return "spawn"
    return "fork"


def run_jobs(job, tasks: list[tuple], *, workers: int, bar) -> tuple[int, int]:
    """Run ``job(*task)`` -> (written, skipped) for every task, in this process or in ``workers``
    worker processes, advancing the progress ``bar``; returns the totals.

    Each worker gets its share of the cores (``worker_threads``) for open3d raycasts, OpenCV,
    OpenMP and BLAS, whose thread pools otherwise each take every core: two workers on two
    cores would run four threads or more and lose time switching and spinning. Workers are
    forked or spawned (``worker_start_method``); the data never depends on which.
    """
    written = skipped = 0

    def add(result: tuple[int, int]) -> None:
        nonlocal written, skipped
        written, skipped = written + result[0], skipped + result[1]
        bar.update(sum(result))

    if workers == 1:
        for task in tasks:
            add(job(*task))
    else:
        threads = worker_threads(workers)
        with _thread_environment(threads), ProcessPoolExecutor(
            max_workers=workers, mp_context=get_context(worker_start_method()), initializer=_start_worker, initargs=(threads,)
        ) as pool:
            for future in as_completed([pool.submit(job, *task) for task in tasks]):
                add(future.result())
    return written, skipped


def check_run_options(*, split: str, count: int, workers: int, shard: tuple[int, int]) -> None:
    """The options every generation run shares (datasets and sequences); ``NocsError`` if bad."""
    if split not in SPLITS:
        raise NocsError(f"--split must be one of {', '.join(SPLITS)}, got {split!r}")
    if count < 1:
        raise NocsError(f"--count must be at least 1, got {count}")
    if workers < 1:
        raise NocsError(f"--workers must be at least 1, got {workers}")
    if not 0 <= shard[0] < shard[1]:
        raise NocsError(f"shard {shard[0]}/{shard[1]}: need 0 <= i < n")


def _intrinsics(scale: float) -> Intrinsics:
    return CAMERA_INTRINSICS if scale == 1.0 else CAMERA_INTRINSICS.scaled(scale)


def _settings(seed: int, context: bool, scale: float, recipe: FrameRecipe) -> dict:
    k = _intrinsics(scale)
    settings = {
        "format": "nocs-studio camera",
        "version": FORMAT_VERSION,
        "shape_stream": SHAPE_STREAM,
        "seed": int(seed),
        "context": bool(context),
        "width": k.width,
        "height": k.height,
        "recipe": {key: value for key, value in asdict(recipe).items() if key not in ("context", "meshes", "backgrounds")},
        "photos": photos_digest(),
    }
    if recipe.meshes:
        settings["meshes"] = {"folder": recipe.meshes, "digest": open_mesh_library(recipe.meshes).digest()}
    if recipe.backgrounds:
        settings["backgrounds"] = {"folder": recipe.backgrounds, "frames": len(open_background_folder(recipe.backgrounds))}
    return json.loads(json.dumps(settings))  # tuples as lists: compares equal to a file read back


def _check_or_write_settings(split_dir: Path, settings: dict) -> None:
    """Record the settings of a new dataset, or refuse to add to one made with others."""
    path = split_dir / CONFIG_NAME
    if path.is_file():
        try:
            existing = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            raise DataError(path, "unreadable settings file; not adding frames to this folder") from None
        for key, value in settings.items():
            if existing.get(key) != value:
                raise DataError(
                    path, f"was generated with {key} = {existing.get(key)!r}, this run has {value!r}; "
                    "use another output folder (nothing was written)",
                )
        return
    if split_dir.is_dir() and any(split_dir.iterdir()):
        raise DataError(split_dir, "holds files that nocs-studio generate did not make (no generate.json); nothing was written")
    atomic_write_text(path, json.dumps(settings, indent=2, sort_keys=True) + "\n")


def _split_code(split: str) -> int:
    return SPLITS.index(split)


def generate_folder(out_dir: str, split: str, folder: int, count: int, seed: int, context: bool, scale: float, recipe: FrameRecipe) -> tuple[int, int]:
    """Generate the missing frames of one folder; returns (written, skipped)."""
    first = folder * FRAMES_PER_FOLDER
    indices = range(first, min(first + FRAMES_PER_FOLDER, count))
    todo = [i for i in indices if not frame_is_complete(out_dir, split, i)]
    if not todo:
        return 0, len(indices)
    intrinsics = _intrinsics(scale)
    code = _split_code(split)
    if recipe.backgrounds:
        real = open_background_folder(recipe.backgrounds)

        def backup(index: int, attempt: int) -> Background:  # the next real frames, in turn
            return real.background((folder + 1 + attempt) % len(real), intrinsics)

        background = real.background(folder % len(real), intrinsics)
        support = detect_support_plane(background, seed=seed) if context else None
    else:
        def backup(index: int, attempt: int) -> Background:
            return sample_tabletop(np.random.default_rng([seed, code, _FALLBACK, index, attempt]), intrinsics=intrinsics).background

        background, support = _procedural_room(seed, code, folder // recipe.folders_per_room, intrinsics, context)
    # the folder's data files in one sync, then the meta files that mark the frames complete
    with deferred_sync():
        metas = [(index, _write_frame_data(background, support, backup, split, seed, index, recipe, out_dir)) for index in todo]
    with deferred_sync():
        for index, lines in metas:
            write_meta(frame_files(out_dir, split, index).meta, lines)
    return len(todo), len(indices) - len(todo)


@lru_cache(maxsize=2)  # a worker's current room and, at a group's end, the previous one
def _procedural_room(seed: int, split_code: int, room: int, intrinsics: Intrinsics, context: bool) -> tuple[Background, SupportPlane | None]:
    """Room ``room`` of a dataset (read-only arrays: every frame of its folders composes on it) and its table."""
    background = sample_tabletop(np.random.default_rng([seed, split_code, _BACKGROUND, room]), intrinsics=intrinsics).background
    for array in (background.rgb, background.depth_m, background.normals):
        array.setflags(write=False)
    return background, detect_support_plane(background, seed=seed) if context else None


def _write_frame_data(
    background: Background, support: SupportPlane | None, backup: Callable[[int, int], Background],
    split: str, seed: int, index: int, recipe: FrameRecipe, out_dir: str,
) -> list[MetaLine]:
    """Compose frame ``index`` on the folder's background (else on ``backup(index, attempt)``), write its data.

    Returns:
        The frame's meta lines (written by the caller once the data is synced).
    """
    rng = np.random.default_rng([seed, _split_code(split), _FRAME, index])
    frame = compose_frame(background, support, split, rng, recipe=recipe)
    attempt = 0
    while frame is None:  # this background has no room left: another one for this frame
        if attempt == 20:
            if recipe.backgrounds:  # the user's frames: say what they lack
                raise DataError(recipe.backgrounds, f"no background frame had room for {recipe.min_total} objects on a "
                                f"table seen from above (frame {index}); use frames that show a free tabletop")
            raise RuntimeError(f"no background fitted {recipe.min_total} objects for frame {index}")
        other = backup(index, attempt)
        other_support = detect_support_plane(other, seed=seed) if recipe.context else None
        frame = compose_frame(other, other_support, split, rng, recipe=recipe)
        attempt += 1
    write_frame_data(out_dir, split, index, frame)
    return frame_meta_lines(frame)


def _shard_folders(count: int, shard: tuple[int, int], recipe: FrameRecipe) -> list[int]:
    """The folders a shard makes: whole procedural rooms (each room is rendered by one machine
    only), or every n-th folder when real backgrounds are used (one frame each)."""
    index, shards = shard
    group = 1 if recipe.backgrounds else recipe.folders_per_room
    return [f for f in range(math.ceil(count / FRAMES_PER_FOLDER)) if (f // group) % shards == index]


def generate_dataset(
    out_dir: str | Path,
    *,
    split: str,
    count: int,
    seed: int = 0,
    context: bool = True,
    workers: int = 1,
    shard: tuple[int, int] = (0, 1),
    scale: float = 1.0,
    recipe: FrameRecipe | None = None,
    meshes: str | Path | None = None,
    backgrounds: str | Path | None = None,
    progress: bool = True,
) -> GenerateSummary:
    """Generate (or complete) ``count`` frames of ``split`` under ``out_dir`` in the CAMERA layout.

    Args:
        out_dir: dataset root (``camera/``, ``gts/`` and ``obj_models/`` go below it).
        split: ``train``, ``val`` or ``test`` (which model instances appear).
        count: frames in the whole dataset (all shards together).
        seed: decides every frame.
        context: objects on the detected table (True) or the non-context baseline (False).
        workers: processes (each takes whole folders).
        shard: (i, n): this run makes the folders of the rooms r with r % n == i (with
            ``backgrounds``: the folders f with f % n == i).
        scale: image size relative to 640x480 (the CAMERA camera, rescaled).
        recipe: frame contents; the default ``FrameRecipe`` otherwise.
        meshes: a folder of mesh files (OBJ/PLY/GLB, or the public ``obj_models`` layout): the
            classes found there are drawn from them (``FrameRecipe.meshes``). Every file is
            checked before anything is written.
        backgrounds: a folder of real RGB-D frames (``real_backgrounds``) instead of procedural
            rooms: folder f of the dataset uses frame f mod N. The frames it needs are read
            before anything is written.
        progress: show a tqdm progress bar.

    Raises:
        NocsError: bad arguments; DataError: the folder holds another dataset.
    """
    check_run_options(split=split, count=count, workers=workers, shard=shard)
    if not 0 < scale <= 1.0 or round(640 * scale) < 32:
        raise NocsError(f"--scale must be in (0.05, 1], got {scale}")
    recipe = replace(recipe or FrameRecipe(), context=context)
    if recipe.folders_per_room < 1:
        raise NocsError(f"--folders-per-room must be at least 1, got {recipe.folders_per_room}")
    if meshes is not None:
        recipe = replace(recipe, meshes=str(Path(meshes).resolve()))
    if recipe.meshes:
        open_mesh_library(recipe.meshes, validate=True)  # a bad mesh stops the run before it writes
    if backgrounds is not None:
        recipe = replace(recipe, backgrounds=str(Path(backgrounds).resolve()))
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DataError(out, "exists and is not a folder")
    folders = _shard_folders(count, shard, recipe)
    if recipe.backgrounds:  # every real frame this run uses must read (before anything is written)
        real = open_background_folder(recipe.backgrounds)
        for i in sorted({f % len(real) for f in folders}):
            real.frame(i)
    split_dir = out / "camera" / split
    _check_or_write_settings(split_dir, _settings(seed, context, scale, recipe))

    total = sum(min(FRAMES_PER_FOLDER, count - f * FRAMES_PER_FOLDER) for f in folders)
    args = [(str(out), split, f, count, seed, context, scale, recipe) for f in folders]
    start = time.perf_counter()
    from tqdm import tqdm

    with tqdm(total=total, unit="frame", disable=not progress, desc=f"generate {split}") as bar:
        written, skipped = run_jobs(generate_folder, args, workers=workers, bar=bar)
    return GenerateSummary(written, skipped, time.perf_counter() - start)
