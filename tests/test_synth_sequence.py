"""Sequences (``generate --sequence``): REAL275 layout, camera poses, GT per frame, scans, determinism."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from nocs_studio.cli import main
from nocs_studio.errors import DataError, NocsError
from nocs_studio.geometry import rotation_angle_deg
from nocs_studio.io.camera_poses import read_camera_poses
from nocs_studio.io.dataset import open_nocs_dataset, open_nocs_sequence
from nocs_studio.io.obj_models import read_real_extents
from nocs_studio.synth.consistency import check_consistency
from nocs_studio.synth.sequence import SequenceSettings, _plan, generate_sequence, generate_sequences
from nocs_studio.synth.trajectory import orbit_trajectory

FRAMES = 8
ARGS = dict(split="test", seed=7, frames=FRAMES, scale=0.25)


def _digests(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("sequence_a")
    folder = generate_sequence(out, **ARGS)
    assert folder == out / "real" / "test" / "scene_1"
    plan = _plan("test", ARGS["seed"], 1, SequenceSettings(frames=FRAMES, scale=ARGS["scale"]))
    return out, folder, plan


def test_real_layout_read_as_a_sequence_with_camera_poses(generated):
    out, folder, plan = generated
    assert sorted(p.name for p in folder.glob("0000_*")) == [f"0000_{k}" for k in ("color.png", "coord.png", "depth.png", "mask.png", "meta.txt")]
    assert (out / "gts" / "real_test" / f"results_real_test_scene_1_{FRAMES - 1:04d}.pkl").is_file()
    sequence = open_nocs_sequence(folder, gts_dir=out / "gts")
    assert len(sequence) == FRAMES and sequence.frame_ids[0] == "scene_1/0000"
    np.testing.assert_array_equal(sequence.camera_to_world, read_camera_poses(folder / "poses.txt"))
    np.testing.assert_allclose(sequence.camera_to_world, plan.camera_to_world, atol=0)
    assert 4 <= sum(o.shape.class_id > 0 for o in plan.objects) <= 8
    for frame in sequence:
        assert frame.rgb.shape == (120, 160, 3) and frame.intrinsics.width == 160
        # every instance of the scene in every frame, ids fixed over the sequence (as REAL275)
        assert [i.instance_id for i in frame.gt.instances] == [o.instance_id for o in plan.objects]
        assert all(i.model_id == o.shape.model_id for i, o in zip(frame.gt.instances, plan.objects))
        assert all(i.pose is not None for i in frame.gt.objects() if i.mask.any())
        # depth is the full scene, as REAL275 stores it: the room behind the objects too
        assert (frame.depth_m > 0).mean() > 0.9


def test_gt_poses_are_the_world_poses_seen_from_each_camera(generated):
    out, folder, plan = generated
    sequence = open_nocs_sequence(folder, gts_dir=out / "gts")
    checked = 0
    for camera_to_world, frame in zip(sequence.camera_to_world, sequence):
        for inst in frame.gt.objects():
            if inst.pose is None:
                continue
            obj = plan.objects[inst.instance_id - 1]
            np.testing.assert_allclose(camera_to_world @ inst.pose.rt, obj.world_rt, atol=1e-9)
            checked += 1
    assert checked >= 4 * FRAMES
    # a static scene resting on the table: upright ones point along world up, lowest vertex on the top
    for obj in plan.objects:
        lowest = (obj.shape.scale_m * obj.shape.mesh.vertices @ obj.rotation.T + obj.translation)[:, 2].min()
        assert abs(lowest - plan.scene.table_top_z) < 1e-9
        assert obj.rotation[2, 1] > 1 - 1e-9 or abs(obj.rotation[2, 1]) < 1e-9  # standing, or a bottle lying


def test_poses_refit_from_coord_and_noisy_depth_agree(generated):
    out, folder, _ = generated
    summary = check_consistency(folder, out / "gts").summary()
    assert summary["frames"] == FRAMES and summary["objects"] >= 3 * FRAMES
    assert summary["rotation_deg"]["median"] < 1.0 and summary["translation_mm"]["median"] < 5.0


def test_scans_are_metric_models_with_their_extents(generated):
    out, _, plan = generated
    import trimesh

    for obj in plan.objects:
        mesh = trimesh.load(out / "obj_models" / "real_test" / f"{obj.shape.model_id}.obj", force="mesh", process=False)
        extents = read_real_extents(out / "obj_models" / "real_test" / f"{obj.shape.model_id}.txt")
        np.testing.assert_allclose(mesh.bounds[1] - mesh.bounds[0], extents, atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(extents), obj.shape.scale_m, rtol=1e-6)  # the pose scale
        np.testing.assert_allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-6)


def test_same_seed_same_bytes_other_seed_other_scene_and_resume(generated, tmp_path):
    out, _, _ = generated
    again = generate_sequence(tmp_path / "b", **ARGS)
    assert _digests(tmp_path / "b") == _digests(out)
    other = generate_sequence(tmp_path / "c", **{**ARGS, "seed": 8})
    assert (other / "poses.txt").read_bytes() != (again / "poses.txt").read_bytes()
    (again / "0003_meta.txt").unlink()  # a frame killed before its meta was written
    (again / "0003_color.png").write_bytes(b"half a png")
    summary = generate_sequences(tmp_path / "b", split="test", seed=7, settings=SequenceSettings(frames=FRAMES, scale=0.25), progress=False)
    assert (summary.written, summary.skipped) == (1, FRAMES - 1)
    assert _digests(tmp_path / "b") == _digests(out)


def test_bad_input_is_one_line_and_writes_nothing(generated, tmp_path, capsys):
    out, _, _ = generated
    before = _digests(out)
    with pytest.raises(DataError, match="seed"):
        generate_sequence(out, **{**ARGS, "seed": 9})
    for argv in (["--frames", "1"], ["--frames", "301"], ["--objects", "0"], ["--count", "0"], ["--no-context"]):
        assert main(["generate", str(tmp_path / "x"), "--sequence", "--count", "1", "--scale", "0.25", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and argv[0] in err[0], err
    assert not (tmp_path / "x").exists()
    with pytest.raises(NocsError, match="scene numbers"):
        generate_sequence(tmp_path / "y", scene=0)
    assert _digests(out) == before


def test_cli_writes_scenes_that_the_reader_opens(tmp_path, capsys):
    assert main(["generate", str(tmp_path), "--sequence", "--count", "2", "--frames", "2", "--objects", "4",
                 "--split", "val", "--scale", "0.2", "--seed", "1"]) == 0
    dataset = open_nocs_dataset(tmp_path / "real" / "val", gts_dir=tmp_path / "gts")
    assert dataset.folders() == ["scene_1", "scene_2"] and len(dataset) == 4
    assert dataset.sequence("scene_2").camera_to_world.shape == (2, 4, 4)
    assert sum(inst.class_id > 0 for inst in dataset[0].gt.instances) == 4


def test_orbit_is_a_smooth_walk_aimed_at_the_table():
    look_at = np.array([0.1, -0.2, 0.7])
    poses = orbit_trajectory(np.random.default_rng(0), look_at, frames=120)
    rotations = poses[:, :3, :3]
    np.testing.assert_allclose(rotations @ np.swapaxes(rotations, 1, 2), np.broadcast_to(np.eye(3), (120, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-12)
    eyes = poses[:, :3, 3]
    assert np.all(eyes[:, 2] > look_at[2] + 0.15)  # above the table, looking down
    # the optical axis passes within a few centimetres of the point
    to_point = look_at - eyes
    along = np.einsum("ij,ij->i", to_point, rotations[:, :, 2])
    miss = np.linalg.norm(to_point - along[:, None] * rotations[:, :, 2], axis=1)
    assert along.min() > 0.4 and miss.max() < 0.08
    # hand-held, not teleporting: small steps between frames, but it does travel around the point
    assert np.linalg.norm(np.diff(eyes, axis=0), axis=1).max() < 0.08
    assert float(rotation_angle_deg(rotations[0], rotations[-1])) > 60.0
    # no wobble: an exact arc at one distance and height
    still = orbit_trajectory(np.random.default_rng(0), look_at, frames=30, wobble=0.0)
    distance = np.linalg.norm(still[:, :3, 3] - look_at, axis=1)
    np.testing.assert_allclose(distance, distance[0], rtol=1e-12)
    np.testing.assert_allclose(still[:, 2, 3], still[0, 2, 3], atol=1e-12)


def test_shards_of_scenes_add_up_to_the_whole(tmp_path):
    settings = SequenceSettings(frames=2, num_objects=4, scale=0.2)
    generate_sequences(tmp_path / "whole", split="val", count=2, seed=2, settings=settings, progress=False)
    for shard in ((1, 2), (0, 2)):
        generate_sequences(tmp_path / "shards", split="val", count=2, seed=2, settings=settings, shard=shard, progress=False)
    assert _digests(tmp_path / "shards") == _digests(tmp_path / "whole")
    assert (tmp_path / "whole" / "real" / "val" / "scene_1" / "poses.txt").read_bytes() != (tmp_path / "whole" / "real" / "val" / "scene_2" / "poses.txt").read_bytes()
