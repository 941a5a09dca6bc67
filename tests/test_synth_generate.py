"""``nocs-studio generate``: CAMERA layout, consistency of the written labels, determinism, shards, resume, bad input."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from nocs_studio.cli import main
from nocs_studio.errors import DataError, NocsError
from nocs_studio.io.dataset import open_nocs_dataset
from nocs_studio.io.obj_models import find_model_extents
from nocs_studio.synth.consistency import check_consistency
from nocs_studio.synth.generate import generate_dataset, parse_shard
from nocs_studio.synth.writer import frame_files

COUNT = 11  # two folders: 10 frames and 1
ARGS = dict(split="val", count=COUNT, seed=4, scale=0.25, progress=False)


def _digests(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("camera_a")
    summary = generate_dataset(out, **ARGS)
    assert (summary.written, summary.skipped) == (COUNT, 0)
    return out


def test_public_layout_and_reader(generated):
    assert (generated / "camera" / "val" / "00000" / "0009_composed.png").is_file()
    assert (generated / "camera" / "val" / "00001" / "0000_coord.png").is_file()
    assert not (generated / "camera" / "val" / "00001" / "0001_color.png").exists()
    assert (generated / "gts" / "val" / "results_val_00001_0000.pkl").is_file()
    dataset = open_nocs_dataset(generated / "camera" / "val", gts_dir=generated / "gts")
    assert len(dataset) == COUNT
    for index in range(COUNT):
        frame = dataset[index]
        assert frame.rgb.shape == (120, 160, 3) and frame.intrinsics.width == 160
        assert len(frame.gt.instances) >= 5  # objects and distractors
        assert any(inst.class_id == 0 for inst in frame.gt.instances)
        objects = frame.gt.objects()
        assert objects and all(inst.pose is not None for inst in objects)
        for inst in frame.gt.instances:
            assert inst.mask.any()  # every listed instance shows
        line = dataset.meta(index)[0]
        extents = find_model_extents(generated / "obj_models", line, split="val")
        assert extents is not None and abs(np.linalg.norm(extents) - 1.0) < 1e-6
        # composed depth (the frame's) covers the background; the object-only depth does not
        assert (frame.depth_m > 0).mean() > 0.7  # less a real sensor's holes and occlusion bands
        assert (dataset.object_depth(index)[np.all([~inst.mask for inst in frame.gt.instances], axis=0)] == 0).all()


def test_poses_refit_from_the_files_match_the_ground_truth(generated):
    report = check_consistency(generated / "camera" / "val", generated / "gts")
    summary = report.summary()
    assert summary["objects"] >= 2 * COUNT
    assert summary["rotation_deg"]["median"] < 1.0 and summary["translation_mm"]["median"] < 5.0
    assert summary["rotation_deg"]["p90"] < 1.0 and summary["translation_mm"]["p90"] < 5.0
    assert summary["scale_percent"]["median"] < 1.0


def test_check_command_reports_agreement_and_catches_a_disagreeing_depth(generated, tmp_path, capsys):
    import json
    import shutil

    from nocs_studio.io.nocs_files import read_depth, write_depth

    out = tmp_path / "check.json"
    assert main(["check", str(generated), "--json", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["agrees"] and summary["objects"] >= 2 * COUNT and summary["translation_mm"]["median"] < 5.0
    assert json.loads(capsys.readouterr().out) == summary
    # depth 10% too far: the NOCS maps no longer agree with the poses -> exit code 1 and a line why
    bad = tmp_path / "bad"
    shutil.copytree(generated, bad)
    for path in (bad / "camera" / "val").rglob("*_depth.png"):
        write_depth(path, read_depth(path) * 1.1)
    assert main(["check", str(bad / "camera" / "val")]) == 1
    assert "disagree" in capsys.readouterr().err
    # a constant NOCS map gives no fit at all: counted, and the medians are beyond any limit
    from nocs_studio.io.nocs_files import read_coord, write_coord

    for path in (bad / "camera" / "val").rglob("*_coord.png"):
        write_coord(path, np.full_like(read_coord(path), 0.5), np.ones(read_coord(path).shape[:2], bool))
    out = tmp_path / "constant.json"
    assert main(["check", str(bad), "--json", str(out)]) == 1
    summary = json.loads(out.read_text())
    assert summary["unfitted_objects"] == summary["objects"] > 0 and summary["rotation_deg"]["median"] is None
    assert "give no fit" in capsys.readouterr().err
    # no GT next to the data: one clear error
    shutil.rmtree(bad / "gts")
    assert main(["check", str(bad)]) == 2
    assert "--gts" in capsys.readouterr().err


def test_context_objects_stand_upright_on_one_plane(generated):
    dataset = open_nocs_dataset(generated / "camera" / "val", gts_dir=generated / "gts")
    ups = np.array([inst.pose.rotation[:, 1] for inst in dataset[0].gt.objects()])
    lying = np.abs(ups @ ups[0]) < 0.5  # a bottle or can on its side is allowed
    assert (ups[~lying] @ ups[0] > 1 - 1e-9).all()


def test_same_seed_same_bytes_and_shards_do_not_collide(generated, tmp_path):
    from nocs_studio.synth.compose import FrameRecipe

    generate_dataset(tmp_path / "again", **ARGS)
    assert _digests(tmp_path / "again") == _digests(generated)
    room_per_folder = FrameRecipe(folders_per_room=1)  # two rooms: one for each shard
    generate_dataset(tmp_path / "single", **ARGS, recipe=room_per_folder)
    for shard in ((1, 2), (0, 2)):
        assert generate_dataset(tmp_path / "shards", shard=shard, **ARGS, recipe=room_per_folder).written > 0
    assert _digests(tmp_path / "shards") == _digests(tmp_path / "single")


@pytest.mark.slow
def test_forked_workers_get_their_threads_and_give_the_same_bytes(generated, tmp_path):
    """A fresh process (no OpenCV, open3d or torch loaded) forks its workers: each gets its share
    of the threads (BLAS included, loaded by the parent) and they write what one process writes."""
    import subprocess
    import sys

    script = (
        "import sys; from nocs_studio.synth.generate import generate_dataset, run_jobs, worker_start_method, worker_threads; "
        "from tests.test_synth_generate import _thread_share; "
        "import numpy; "  # its BLAS, loaded for every core
        "print(worker_start_method()); "
        "print(run_jobs(_thread_share, [(worker_threads(2),)] * 2, workers=2, bar=type('Bar', (), {'update': lambda self, n: None})())); "
        f"generate_dataset(sys.argv[1], workers=2, **{ARGS!r})"
    )
    done = subprocess.run([sys.executable, "-c", script, str(tmp_path / "forked")], capture_output=True, text=True,
                          timeout=300, cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["fork", "(2, 0)"]
    assert _digests(tmp_path / "forked") == _digests(generated)


def test_a_process_that_loaded_opencv_spawns_its_workers():
    import cv2  # noqa: F401  (a fork after one of its parallel calls hangs)

    from nocs_studio.synth.generate import worker_start_method

    assert worker_start_method() == "spawn"


def test_shards_take_whole_rooms():
    from dataclasses import replace

    from nocs_studio.synth.compose import FrameRecipe
    from nocs_studio.synth.generate import _shard_folders

    recipe = FrameRecipe(folders_per_room=5)
    shards = [_shard_folders(195, (i, 3), recipe) for i in range(3)]  # 20 folders, 4 rooms
    assert sorted(sum(shards, [])) == list(range(20))
    for i, folders in enumerate(shards):
        assert {f // 5 for f in folders} == {r for r in range(4) if r % 3 == i}
    # real backgrounds (a frame per folder): every n-th folder
    assert _shard_folders(195, (1, 3), replace(recipe, backgrounds="frames")) == list(range(1, 20, 3))


def _background_depth_gap(root: Path, a: int, b: int) -> float:
    """Median |depth| difference of frames a and b where neither shows an object (metres)."""
    dataset = open_nocs_dataset(root / "camera" / "val", gts_dir=root / "gts")
    free = [np.all([~inst.mask for inst in dataset[i].gt.instances], axis=0) for i in (a, b)]
    both = free[0] & free[1] & (dataset[a].depth_m > 0) & (dataset[b].depth_m > 0)
    return float(np.median(np.abs(dataset[a].depth_m - dataset[b].depth_m)[both]))


def test_consecutive_folders_share_a_room_unless_told_otherwise(generated, tmp_path):
    from nocs_studio.synth.compose import FrameRecipe

    assert _background_depth_gap(generated, 0, 10) < 0.02  # folders 0 and 1: one room, sensor noise apart (~5 mm)
    generate_dataset(tmp_path, **ARGS, recipe=FrameRecipe(folders_per_room=1))
    assert _background_depth_gap(tmp_path, 0, 10) > 0.05  # a room per folder
    first = {k: v for k, v in _digests(tmp_path).items() if "/00000/" in k}
    assert first and all(_digests(generated)[k] == v for k, v in first.items())  # room 0 is the same room
    with pytest.raises(NocsError, match="folders-per-room"):
        generate_dataset(tmp_path / "x", **ARGS, recipe=FrameRecipe(folders_per_room=0))


def test_resume_skips_complete_and_rewrites_partial_frames(generated, tmp_path):
    generate_dataset(tmp_path, **{**ARGS, "count": 3})
    files = frame_files(tmp_path, "val", 1)
    files.meta.unlink()  # a frame killed before its meta was written...
    files.color.write_bytes(b"half a png")  # ...with a broken colour file
    summary = generate_dataset(tmp_path, **{**ARGS, "count": 3})
    assert (summary.written, summary.skipped) == (1, 2)
    reference = _digests(generated)
    for name, digest in _digests(tmp_path).items():
        if "/00000/000" in name and name.split("/")[-1][:4] in ("0000", "0001", "0002"):
            assert reference[name] == digest, name


def test_refuses_another_seed_without_touching_files(generated, capsys):
    before = _digests(generated)
    with pytest.raises(DataError, match="seed"):
        generate_dataset(generated, **{**ARGS, "seed": 5})
    assert main(["generate", str(generated), "--split", "val", "--count", "11", "--seed", "5", "--scale", "0.25"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "generate.json" in err[0] and "seed" in err[0]
    assert _digests(generated) == before


def test_bad_arguments(tmp_path, capsys):
    with pytest.raises(NocsError, match="count"):
        generate_dataset(tmp_path / "x", split="val", count=0, progress=False)
    assert main(["generate", str(tmp_path / "y"), "--count", "0"]) == 2
    assert "--count must be at least 1" in capsys.readouterr().err
    assert main(["generate", str(tmp_path / "y"), "--count", "5", "--folders-per-room", "0"]) == 2
    assert "--folders-per-room must be at least 1" in capsys.readouterr().err
    assert main(["generate", str(tmp_path / "y"), "--sequence", "--count", "1", "--folders-per-room", "5"]) == 2
    assert "does not take --folders-per-room" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()
    assert parse_shard("1/3") == (1, 3)
    for text in ("3/3", "a/b", "1", "-1/2"):
        with pytest.raises(NocsError):
            parse_shard(text)
    foreign = tmp_path / "foreign"
    (foreign / "camera" / "val").mkdir(parents=True)
    (foreign / "camera" / "val" / "notes.txt").write_text("mine")
    with pytest.raises(DataError, match="did not make"):
        generate_dataset(foreign, **ARGS)


def test_no_context_objects_float_at_random_poses(tmp_path):
    generate_dataset(tmp_path, **{**ARGS, "count": 2}, context=False)
    dataset = open_nocs_dataset(tmp_path / "camera" / "val", gts_dir=tmp_path / "gts")
    ups = np.array([inst.pose.rotation[:, 1] for i in range(2) for inst in dataset[i].gt.objects()])
    assert np.abs(ups @ ups[0]).min() < 0.9  # not all upright on one plane


def test_a_frame_never_repeats_a_model():
    from nocs_studio.synth.compose import FrameRecipe, draw_shapes

    recipe = FrameRecipe(objects=(6, 6), distractors=(3, 3), pool_sizes={"train": 6, "val": 6, "test": 6})
    for seed in range(20):
        shapes = draw_shapes("train", np.random.default_rng(seed), recipe)
        keys = [(s.class_id, s.instance_id) for s in shapes]
        assert len(keys) == 9 and len(set(keys)) == 9
        assert all(s.split == "train" for s in shapes)
    tiny = FrameRecipe(objects=(6, 6), distractors=(3, 3), pool_sizes={"train": 1, "val": 1, "test": 1})
    assert len(draw_shapes("train", np.random.default_rng(0), tiny)) == 9  # runs out, repeats, ends


def test_a_folder_is_synced_once_for_its_data_and_once_for_its_meta_files(tmp_path, monkeypatch):
    import os

    import nocs_studio.io.atomic as atomic

    fsyncs, syncs = [], []
    real_fsync, real_sync = os.fsync, atomic._sync_filesystems
    monkeypatch.setattr(atomic.os, "fsync", lambda fd: (fsyncs.append(fd), real_fsync(fd))[1])
    monkeypatch.setattr(atomic, "_sync_filesystems", lambda folders: (syncs.append(set(folders)), real_sync(folders))[1])
    generate_dataset(tmp_path, **{**ARGS, "count": 3})
    assert len(fsyncs) == 2  # generate.json and its folder; the 3 frames' ~30 files add none
    assert len(syncs) == 2 and frame_files(tmp_path, "val", 0).folder in syncs[1]  # data, then the meta files
    assert all(frame_files(tmp_path, "val", i).meta.is_file() for i in range(3))
    assert not list(tmp_path.rglob("*.tmp"))  # every temporary file was renamed into place


def _thread_share(expected: int) -> tuple[int, int]:
    """A ``run_jobs`` job: (1, 0) when this process raycasts, runs OpenCV and sees OpenMP / BLAS
    limited to ``expected`` threads, else (0, 1)."""
    import os

    import cv2

    from nocs_studio.synth.raycasting import ray_threads

    from threadpoolctl import threadpool_info

    limits = {os.environ.get(name) for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    blas = {pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"}
    ok = ray_threads() == expected and cv2.getNumThreads() == expected and limits == {str(expected)} and blas <= {expected}
    return int(ok), int(not ok)


@pytest.mark.slow
def test_each_worker_gets_its_share_of_the_threads(monkeypatch):
    import os

    from nocs_studio.synth.generate import run_jobs, worker_threads

    class Bar:
        def update(self, n):
            pass

    monkeypatch.setenv("OMP_NUM_THREADS", "7")
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    share = worker_threads(2)
    assert share == max(1, len(os.sched_getaffinity(0)) // 2)
    assert run_jobs(_thread_share, [(share,), (share,)], workers=2, bar=Bar()) == (2, 0)
    assert os.environ["OMP_NUM_THREADS"] == "7" and "OPENBLAS_NUM_THREADS" not in os.environ  # restored
