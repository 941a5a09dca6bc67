"""``nocs-studio demo``: the cached demo sequence (built once, reused, rebuilt when broken, never half
installed) and the command's choice of checkpoint; ``view``'s default model."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nocs_studio import demo, pipeline
from nocs_studio.cli import main
from nocs_studio.io.dataset import FrameFiles, open_nocs_sequence

FRAMES = 3
SCALE = 0.25  # 160x120: the recipe is the demo's, only smaller


@pytest.fixture(autouse=True)
def small_demo(monkeypatch):
    """Every demo built here (the CLI's too) is 160x120."""
    monkeypatch.setattr(demo, "DEMO_SCALE", SCALE)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A cache holding the small demo, built once by ``demo_sequence``; returns (cache, scene folder)."""
    cache = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(demo, "DEMO_SCALE", SCALE)
        scene = demo.demo_sequence(cache, frames=FRAMES, progress=False)
    return cache, scene


def _copy_build(source_root):
    """A stand-in for the generator that copies a finished build (the real one is tested once, above)."""
    calls = []

    def build(root, recipe, *, workers, progress):
        calls.append(root)
        shutil.copytree(source_root, root, dirs_exist_ok=True)

    return build, calls


def _no_build(root, recipe, *, workers, progress):
    raise AssertionError("the cached demo should have been reused")


@pytest.fixture()
def tiny_checkpoint(tmp_path):
    path = tmp_path / "tiny.pt"
    path.write_bytes(b"the CLI only checks that the file exists; the viewer is replaced below")
    return path


@pytest.fixture()
def served(monkeypatch):
    """Replaces ``run_viewer`` with a recorder of its arguments (the real one is in tests/e2e)."""
    import viewer.serve

    calls = []
    monkeypatch.setattr(viewer.serve, "run_viewer", lambda path, **kwargs: calls.append((path, kwargs)))
    return calls


def test_build_writes_the_recipe_sequence_under_a_versioned_name(built):
    cache, scene = built
    root = cache / f"demo-v{demo.DEMO_VERSION}" / f"{FRAMES}f-160x120"
    assert scene == root / "real" / "test" / "scene_1"
    sequence = open_nocs_sequence(scene, gts_dir=root / "gts")
    assert len(sequence) == FRAMES and sequence.camera_to_world.shape == (FRAMES, 4, 4)
    frame = sequence[FRAMES - 1]
    assert frame.rgb.shape == (120, 160, 3)
    # The recipe's 6 category objects and 1 distractor are listed in every frame, GT poses attached.
    classes = [inst.class_id for inst in frame.gt.instances]
    assert len(classes) == 7 and classes.count(0) == 1
    visible = [inst for inst in frame.gt.objects() if inst.mask.any()]
    assert visible and all(inst.pose is not None for inst in visible)
    # Nothing but the finished build is left in the cache (the temporary folder was renamed).
    assert sorted(p.name for p in root.parent.iterdir()) == [root.name]


def test_second_run_reuses_the_cache(built, monkeypatch):
    cache, scene = built
    stamp = (scene / "0000_color.png").stat().st_mtime_ns
    monkeypatch.setattr(demo, "_build", _no_build)
    assert demo.demo_sequence(cache, frames=FRAMES, progress=False) == scene
    assert (scene / "0000_color.png").stat().st_mtime_ns == stamp


@pytest.mark.parametrize("damage", ["missing frame", "corrupt image", "no poses"])
def test_a_broken_cache_is_rebuilt(built, tmp_path, monkeypatch, capsys, damage):
    cache, scene = built
    good_root = scene.parents[2]
    root = demo.demo_root(tmp_path, frames=FRAMES)
    shutil.copytree(good_root, root)
    broken_scene = root / "real" / "test" / "scene_1"
    if damage == "missing frame":
        (broken_scene / "0002_depth.png").unlink()
    elif damage == "corrupt image":
        (broken_scene / "0000_color.png").write_bytes(b"not a png")
    else:
        (broken_scene / "poses.txt").unlink()
    build, calls = _copy_build(good_root)
    monkeypatch.setattr(demo, "_build", build)
    assert demo.demo_sequence(tmp_path, frames=FRAMES, progress=True) == broken_scene
    assert f"{root} is broken" in capsys.readouterr().err
    assert len(calls) == 1 and calls[0].parent == root.parent and calls[0].name.startswith(f".{root.name}.")
    assert (broken_scene / "0000_color.png").read_bytes() == (scene / "0000_color.png").read_bytes()
    assert len(open_nocs_sequence(broken_scene)) == FRAMES
    assert sorted(p.name for p in root.parent.iterdir()) == [root.name]  # the broken copy went too


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_killed_build_leaves_no_cache_and_its_leftover_is_ignored(built, tmp_path, monkeypatch):
    cache, scene = built
    root = demo.demo_root(tmp_path, frames=FRAMES)
    host = socket.gethostname()
    # Leftovers of earlier runs: one whose process is gone, one of a live process, one of another host.
    leftovers = {name: root.parent / f".{root.name}.{name}.abc123" for name in
                 (f"{host}.{_dead_pid()}", f"{host}.{os.getpid()}", "elsewhere.1")}
    for folder in leftovers.values():
        shutil.copytree(scene.parents[2] / "obj_models", folder / "obj_models")  # a partial build

    def killed(build_root, recipe, *, workers, progress):
        (build_root / "real").mkdir()
        raise KeyboardInterrupt  # Ctrl-C in the middle of the build

    monkeypatch.setattr(demo, "_build", killed)
    with pytest.raises(KeyboardInterrupt):
        demo.demo_sequence(tmp_path, frames=FRAMES, progress=False)
    assert not root.exists()  # no half cache under the final name, and this run's temp folder is gone
    names = {p.name for p in root.parent.iterdir()}
    assert names == {leftovers[f"{host}.{os.getpid()}"].name, leftovers["elsewhere.1"].name}

    # The next run ignores the partial folders and builds a complete sequence.
    build, calls = _copy_build(scene.parents[2])
    monkeypatch.setattr(demo, "_build", build)
    assert demo.demo_sequence(tmp_path, frames=FRAMES, progress=False) == root / "real" / "test" / "scene_1"
    assert len(calls) == 1 and calls[0] not in leftovers.values()
    assert len(open_nocs_sequence(root / "real" / "test" / "scene_1")) == FRAMES


def test_a_build_that_lost_the_race_uses_the_winner(built, tmp_path, monkeypatch):
    cache, scene = built
    root = demo.demo_root(tmp_path, frames=FRAMES)

    def other_run_finishes_first(build_root, recipe, *, workers, progress):
        shutil.copytree(scene.parents[2], root)
        shutil.copytree(scene.parents[2], build_root, dirs_exist_ok=True)
        (build_root / "mine").write_text("this build")

    monkeypatch.setattr(demo, "_build", other_run_finishes_first)
    demo.demo_sequence(tmp_path, frames=FRAMES, progress=False)
    assert not (root / "mine").exists() and sorted(p.name for p in root.parent.iterdir()) == [root.name]


def test_default_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("NOCS_STUDIO_CACHE", str(tmp_path / "a"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "b"))
    assert demo.default_cache_dir() == tmp_path / "a"
    monkeypatch.delenv("NOCS_STUDIO_CACHE")
    assert demo.default_cache_dir() == tmp_path / "b" / "nocs-studio"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert demo.default_cache_dir() == tmp_path / "home" / ".cache" / "nocs-studio"


# ----------------------------------------------------------------------------------------------- CLI
def _one_error_line(capsys, *words):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("nocs-studio "), err
    assert "Traceback" not in err[0] and all(w in err[0] for w in words), err[0]


def test_demo_without_any_checkpoint_exits_2_with_one_line(tmp_path, monkeypatch, capsys, served):
    missing = tmp_path / "models" / "nocs_cpu.pt"
    monkeypatch.setattr(pipeline, "SHIPPED_CHECKPOINT", missing)
    assert main(["demo", "--cache", str(tmp_path / "cache")]) == 2
    _one_error_line(capsys, str(missing), "--model")
    assert not (tmp_path / "cache").exists() and not served  # failed before building anything


def test_demo_with_a_missing_model_file_exits_2(tmp_path, capsys, served):
    assert main(["demo", "--cache", str(tmp_path / "cache"), "--model", str(tmp_path / "nope.pt")]) == 2
    _one_error_line(capsys, "nope.pt", "checkpoint not found")
    assert not served


def test_demo_with_frames_out_of_range_exits_2(tmp_path, tiny_checkpoint, capsys, served):
    assert main(["demo", "--cache", str(tmp_path), "--frames", "1", "--model", str(tiny_checkpoint)]) == 2
    _one_error_line(capsys, "--frames")
    assert not served


def test_demo_serves_the_cached_sequence_with_the_given_model(built, tiny_checkpoint, monkeypatch, served, capsys):
    cache, scene = built
    monkeypatch.setattr(demo, "_build", _no_build)
    assert main(["demo", "--cache", str(cache), "--frames", str(FRAMES), "--model", str(tiny_checkpoint),
                 "--port", "0", "--host", "127.0.0.2"]) == 0
    assert served == [(scene, {"model": tiny_checkpoint, "device": "auto", "host": "127.0.0.2", "port": 0})]
    assert str(scene.parents[2]) in capsys.readouterr().err


def test_demo_uses_the_shipped_checkpoint_by_default(built, tiny_checkpoint, monkeypatch, served):
    cache, scene = built
    monkeypatch.setattr(pipeline, "SHIPPED_CHECKPOINT", tiny_checkpoint)
    monkeypatch.setattr(demo, "_build", _no_build)
    assert main(["demo", "--cache", str(cache), "--frames", str(FRAMES)]) == 0
    assert served[0][0] == scene and served[0][1]["model"] == tiny_checkpoint and served[0][1]["port"] == 8080


def test_demo_builds_into_the_environment_cache(built, tiny_checkpoint, tmp_path, monkeypatch, served):
    cache, scene = built
    monkeypatch.setenv("NOCS_STUDIO_CACHE", str(tmp_path / "env-cache"))
    build, calls = _copy_build(scene.parents[2])
    monkeypatch.setattr(demo, "_build", build)
    assert main(["demo", "--frames", str(FRAMES), "--model", str(tiny_checkpoint)]) == 0
    expected = tmp_path / "env-cache" / f"demo-v{demo.DEMO_VERSION}" / f"{FRAMES}f-160x120" / "real" / "test" / "scene_1"
    assert len(calls) == 1 and served[0][0] == expected
    np.testing.assert_array_equal(open_nocs_sequence(expected)[0].rgb, open_nocs_sequence(scene)[0].rgb)


@pytest.mark.parametrize(("flags", "expected"), [
    ([], "shipped"),
    (["--no-model"], None),
    (["--results", "RESULTS"], None),
    (["--model", "OTHER"], "other"),
])
def test_view_runs_the_shipped_checkpoint_unless_told_otherwise(built, tmp_path, monkeypatch, served, flags, expected):
    cache, scene = built
    paths = {"shipped": tmp_path / "nocs_cpu.pt", "other": tmp_path / "other.pt"}
    paths["shipped"].write_bytes(b"x")
    monkeypatch.setattr(pipeline, "SHIPPED_CHECKPOINT", paths["shipped"])
    flags = [{"RESULTS": str(tmp_path), "OTHER": str(paths["other"])}.get(f, f) for f in flags]
    assert main(["view", str(scene), *flags]) == 0
    model = served[0][1]["model"]
    assert (Path(model) if model is not None else None) == (paths[expected] if expected else None)


def test_view_without_a_shipped_checkpoint_shows_the_data_only(built, tmp_path, monkeypatch, served):
    cache, scene = built
    monkeypatch.setattr(pipeline, "SHIPPED_CHECKPOINT", tmp_path / "missing.pt")
    assert main(["view", str(scene)]) == 0
    assert served[0][1]["model"] is None and served[0][1]["results_dir"] is None


def test_view_refuses_model_with_no_model(built, tmp_path, capsys, served):
    cache, scene = built
    assert main(["view", str(scene), "--model", str(tmp_path / "a.pt"), "--no-model"]) == 2
    _one_error_line(capsys, "--no-model")
    assert not served


def test_workers_start_only_for_enough_frames(monkeypatch):
    monkeypatch.setattr(demo.os, "sched_getaffinity", lambda pid: {0, 1, 2, 3, 4, 5, 6, 7}, raising=False)
    assert [demo.default_workers(n) for n in (3, 19, 20, 40, 300)] == [1, 1, 2, 4, 4]
    monkeypatch.setattr(demo.os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert demo.default_workers(40) == 1
