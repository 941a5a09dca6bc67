"""The demo sequence behind ``nocs-studio demo``: one generated tabletop scene, built once and cached.

The demo must work offline on a fresh machine, so its data is made with the project's own CAMERA
engine (``synth.sequence``) rather than downloaded. Building takes a minute or so; the result is
kept in a cache folder (``default_cache_dir``) under a name that carries the recipe's version, so a
change of recipe never reuses old frames::

    CACHE/demo-v1/<frames>f-<width>x<height>/real/test/scene_1/...   (+ gts/, obj_models/)

A build writes into a temporary sibling folder and renames it into place only once every frame
is written and the result opens, so a killed first run never leaves a half cache under the
final name; the next run ignores (and, once its process is gone, removes) the leftover.
"""

from __future__ import annotations

import os
import shutil
import socket
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .errors import DataError, NocsError

DEMO_VERSION = 1
"""Bump when the recipe changes: the cache folder name carries it, so old caches are not reused."""
DEMO_FRAMES = 40
DEMO_SCALE = 1.0
"""Image size relative to 640x480 (the training data's size; tests make it smaller)."""
CACHE_ENV = "NOCS_STUDIO_CACHE"
MAX_WORKERS = 4
"""Processes a build uses at most: each plans the scene once and holds it, so more cost memory for
little gain on 40 frames. More than one also makes the progress bar move: with one process the
generator reports its frames only once all are done."""


@dataclass(frozen=True)
class DemoRecipe:
    """What decides the demo sequence's bytes.

    Attributes:
        frames: frames in the sequence.
        scale: image size relative to 640x480.
        split: which model instances appear (``test``: shapes the model never trained on).
        seed: the scene's seed.
        num_objects: category objects on the table.
        distractors: non-category objects among them.
    """

    frames: int = DEMO_FRAMES
    scale: float = DEMO_SCALE
    split: str = "test"
    seed: int = 7
    num_objects: int = 6
    distractors: int = 1

    @property
    def folder_name(self) -> str:
        """The variant's folder name below ``demo-v<N>``, e.g. ``40f-640x480``."""
        k = self.sequence_settings().intrinsics
        return f"{self.frames}f-{k.width}x{k.height}"

    def sequence_settings(self):
        """The generator's settings for this recipe (``synth.sequence.SequenceSettings``)."""
        from .synth.sequence import SequenceSettings

        return SequenceSettings(frames=self.frames, num_objects=self.num_objects, distractors=self.distractors,
                                noise=True, scale=self.scale)


def default_cache_dir() -> Path:
    """``$NOCS_STUDIO_CACHE``, else ``$XDG_CACHE_HOME/nocs-studio``, else ``~/.cache/nocs-studio``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "nocs-studio"


def demo_root(cache_dir: str | Path | None = None, *, frames: int = DEMO_FRAMES, scale: float | None = None) -> Path:
    """The dataset root the demo sequence of ``frames`` frames is cached in (it may not exist yet)."""
    recipe = _recipe(frames, scale)
    return Path(cache_dir if cache_dir is not None else default_cache_dir()) / f"demo-v{DEMO_VERSION}" / recipe.folder_name


def demo_sequence(
    cache_dir: str | Path | None = None,
    *,
    frames: int = DEMO_FRAMES,
    scale: float | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> Path:
    """The demo sequence's scene folder, built into the cache on first use and reused after.

    A cached copy is reused when it opens with all its frames; a broken one is rebuilt.

    Args:
        cache_dir: cache folder (default ``default_cache_dir()``).
        frames: frames in the sequence (2..300).
        scale: image size relative to 640x480 (default ``DEMO_SCALE``).
        workers: processes rendering the frames (default ``default_workers(frames)``).
        progress: show tqdm progress bars while building.

    Returns:
        The scene folder (``.../real/test/scene_1``; its ``gts`` and ``obj_models`` lie beside
        ``real``), ready for ``nocs_studio.io.open_source``.

    Raises:
        NocsError: bad ``frames`` / ``scale``; DataError: the cache folder cannot be written.
    """
    recipe = _recipe(frames, scale)
    recipe.sequence_settings().check()  # out-of-range frames or scale: one line, before anything is written
    final = demo_root(cache_dir, frames=frames, scale=scale)
    problem = _problem(final, recipe)
    if problem is None:
        return _scene(final, recipe)
    if progress and problem != "missing":
        print(f"the cached demo sequence {final} is broken ({problem}): rebuilding it", file=sys.stderr)
    parent = final.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        _remove_dead_builds(parent, final.name)
        build = Path(tempfile.mkdtemp(dir=parent, prefix=_temp_prefix(final.name)))
    except OSError as exc:
        raise DataError(parent, f"cannot write the cache folder ({exc.strerror or exc}); give another with --cache") from None
    try:
        _build(build, recipe, workers=workers or default_workers(recipe.frames), progress=progress)
        problem = _problem(build, recipe)
        if problem is not None:  # the generator's own output should always open: a bug, not user input
            raise RuntimeError(f"the demo sequence just built does not open: {problem}")
        _install(build, final, recipe)
    except BaseException:
        shutil.rmtree(build, ignore_errors=True)
        raise
    return _scene(final, recipe)


def _recipe(frames: int, scale: float | None) -> DemoRecipe:
    # DEMO_SCALE is read at call time so that tests can shrink the demo for every caller.
    return DemoRecipe(frames=frames, scale=DEMO_SCALE if scale is None else scale)


def _scene(root: Path, recipe: DemoRecipe) -> Path:
    from .synth.sequence import scene_folder

    return scene_folder(root, recipe.split, 1)


def default_workers(frames: int) -> int:
    """The usable cores, at most ``MAX_WORKERS`` and one per 10 frames (starting a process costs seconds)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(1, min(MAX_WORKERS, cores, frames // 10))


def _build(root: Path, recipe: DemoRecipe, *, workers: int, progress: bool) -> None:
    from .synth.sequence import generate_sequences

    # Frames are a pure function of their index, so any number of workers writes the same bytes.
    generate_sequences(root, split=recipe.split, count=1, seed=recipe.seed, settings=recipe.sequence_settings(),
                       workers=workers, progress="building the demo sequence" if progress else False)


def _problem(root: Path, recipe: DemoRecipe) -> str | None:
    """Why the dataset at ``root`` is not a usable demo sequence of ``recipe``, or None if it is."""
    if not root.is_dir():
        return "missing"
    from .io.dataset import FrameFiles, open_nocs_sequence
    from .synth.sequence import sequence_gt_path

    scene = _scene(root, recipe)
    try:
        sequence = open_nocs_sequence(scene, gts_dir=root / "gts")
        if len(sequence) != recipe.frames or sequence.camera_to_world is None:
            return f"{len(sequence)} frames of {recipe.frames}, poses {'found' if sequence.camera_to_world is not None else 'missing'}"
        for index in range(recipe.frames):
            files = FrameFiles(scene, f"{index:04d}")
            for path in (files.color, files.depth, files.mask, files.coord, files.meta,
                         sequence_gt_path(root, recipe.split, 1, index)):
                if not path.is_file():
                    return f"{path} is missing"
        first = sequence[0]  # decodes the images, mask and NOCS map
        if first.gt is None or not first.gt.objects():
            return "frame 0 has no labelled objects"
    except (NocsError, OSError, ValueError) as exc:
        return str(exc)
    return None


def _install(build: Path, final: Path, recipe: DemoRecipe) -> None:
    """Rename the finished ``build`` to ``final``, replacing a broken ``final`` (kept if another run made a good one)."""
    try:
        os.rename(build, final)
        return
    except OSError:
        if not final.exists():
            raise
    if _problem(final, recipe) is None:  # another demo run finished first: use its copy
        shutil.rmtree(build, ignore_errors=True)
        return
    # Move the broken copy aside first, so that the final name only ever holds a complete build.
    broken = Path(tempfile.mkdtemp(dir=final.parent, prefix=_temp_prefix(final.name)))
    os.rename(final, broken / "old")
    os.rename(build, final)
    shutil.rmtree(broken, ignore_errors=True)


def _temp_prefix(name: str) -> str:
    """Temporary build folders are ``.<name>.<host>.<pid>.<random>``: hidden, and their owner known."""
    return f".{name}.{socket.gethostname()}.{os.getpid()}."


def _remove_dead_builds(parent: Path, name: str) -> None:
    """Delete leftover temporary builds of ``name`` whose process (on this host) is gone."""
    host = socket.gethostname()
    for path in parent.glob(f".{name}.*"):
        owner_host, _, rest = path.name[len(name) + 2 :].rpartition(".")[0].rpartition(".")
        if owner_host != host or not rest.isdigit():
            continue  # another machine's build (a shared cache folder): not ours to judge
        if not _process_alive(int(rest)):
            shutil.rmtree(path, ignore_errors=True)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
