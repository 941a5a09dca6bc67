"""Export: the REAL275 layout read back by the project's reader, BOP files, and all-or-nothing replacement."""

from __future__ import annotations

import json

import numpy as np
import pytest

from annotate.export import EXPORT_MARKER, export_real275
from annotate.object_model import load_scan
from annotate.render_labels import LabelObject
from annotate.sequence_eval import truth_objects
from nocs_studio.errors import DataError
from nocs_studio.io.dataset import open_nocs_dataset, open_nocs_sequence
from nocs_studio.io.obj_models import read_real_extents
from nocs_studio.io.nocs_files import read_mask


@pytest.fixture(scope="module")
def labelled(tiny_sequence):
    sequence = open_nocs_sequence(tiny_sequence / "real" / "test" / "scene_1", gts_dir=tiny_sequence / "gts")
    truths = truth_objects(list(sequence), sequence.camera_to_world)
    objects = [LabelObject(k + 1, t.class_id, load_scan(tiny_sequence / "obj_models" / "real_test" / f"{t.model_id}.obj",
                                                         class_id=t.class_id), t.world_pose, t.model_id)
               for k, t in enumerate(truths)]
    return sequence, truths, objects


def test_the_export_reads_back_as_real275_with_the_true_labels(tmp_path, labelled):
    sequence, truths, objects = labelled
    summary = export_real275(tmp_path / "out", sequence, sequence.camera_to_world, objects, split="test", scene=3, bop=True)
    assert summary.frames == len(sequence) and summary.objects == len(objects)
    dataset = open_nocs_dataset(tmp_path / "out", gts_dir=tmp_path / "out" / "gts")
    assert dataset.folders() == ["real/test/scene_3"]
    assert len(dataset) == len(sequence)
    ious = []
    for index in range(len(dataset)):
        mine, truth_frame = dataset[index], sequence[index]
        np.testing.assert_array_equal(mine.rgb, truth_frame.rgb)
        np.testing.assert_allclose(mine.depth_m, truth_frame.depth_m, atol=6e-4)
        for obj, truth in zip(objects, truths):
            inst = next(i for i in mine.gt.instances if i.instance_id == obj.instance_id)
            gt = next(i for i in truth_frame.gt.instances if i.instance_id == truth.instance_id)
            assert inst.class_id == truth.class_id and inst.model_id == truth.model_id
            if gt.mask.any():
                ious.append(np.count_nonzero(inst.mask & gt.mask) / np.count_nonzero(inst.mask | gt.mask))
            if inst.mask.any():  # a GT pickle entry with the frame's pose, matched by instance id
                assert inst.pose is not None
                np.testing.assert_allclose(inst.pose.rt, gt.pose.rt, atol=1e-6)
                np.testing.assert_allclose(inst.pose.extents, gt.pose.extents, atol=1e-6)
            else:
                assert inst.pose is None
    assert np.mean(ious) > 0.97
    for obj, truth in zip(objects, truths):
        np.testing.assert_allclose(read_real_extents(tmp_path / "out" / "obj_models" / "real_test" / f"{obj.name}.txt"),
                                   truth.size_m, rtol=1e-6)
    # the dataset's own camera poses
    np.testing.assert_allclose(dataset.sequence().camera_to_world, sequence.camera_to_world, atol=1e-12)
    # BOP: poses in millimetres and one visible mask per listed object
    bop = tmp_path / "out" / "bop" / "test" / "000003"
    scene_gt = json.loads((bop / "scene_gt.json").read_text())
    camera = json.loads((bop / "scene_camera.json").read_text())
    assert set(scene_gt) == set(camera) == {str(i) for i in range(len(sequence))}
    first = scene_gt["0"][0]
    pose = dataset[0].gt.instances[first["obj_id"] - 1].pose
    np.testing.assert_allclose(first["cam_t_m2c"], 1000 * pose.translation, atol=1e-6)
    mask = read_mask(bop / "mask_visib" / "000000_000000.png")
    np.testing.assert_array_equal(mask == 255, dataset[0].gt.instances[first["obj_id"] - 1].mask)


def test_a_failed_export_leaves_the_previous_one_whole(tmp_path, labelled):
    sequence, _, objects = labelled
    out = tmp_path / "out"
    export_real275(out, sequence, sequence.camera_to_world, objects[:2])
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}

    def fail(done: int, total: int) -> None:
        if done == 3:
            raise KeyboardInterrupt  # a user's Ctrl-C half-way

    with pytest.raises(KeyboardInterrupt):
        export_real275(out, sequence, sequence.camera_to_world, objects, progress=fail)
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary folder left behind
    # a complete export replaces it
    export_real275(out, sequence, sequence.camera_to_world, objects)
    assert len(json.loads((out / EXPORT_MARKER).read_text())["objects"]) == len(objects)
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_export_never_replaces_a_folder_it_did_not_write(tmp_path, labelled):
    sequence, _, objects = labelled
    precious = tmp_path / "mine"
    precious.mkdir()
    (precious / "notes.txt").write_text("keep me")
    with pytest.raises(DataError, match="not an annotation export"):
        export_real275(precious, sequence, sequence.camera_to_world, objects)
    assert (precious / "notes.txt").read_text() == "keep me"


def test_frames_without_depth_still_get_their_labels(tmp_path, labelled):
    from dataclasses import replace

    from nocs_studio.frames import Sequence

    sequence, _, objects = labelled
    frames = [replace(f, depth_m=np.zeros_like(f.depth_m)) if i == 2 else f for i, f in enumerate(sequence)]
    holed = Sequence(sequence.frame_ids, lambda i: frames[i], camera_to_world=sequence.camera_to_world)
    export_real275(tmp_path / "out", holed, sequence.camera_to_world, objects)
    dataset = open_nocs_dataset(tmp_path / "out", gts_dir=tmp_path / "out" / "gts")
    assert not dataset[2].depth_m.any()
    truth = sequence[2].gt
    for obj in objects:  # no measured depth: nothing occludes, so the mask covers at least the GT's
        mine = next(i for i in dataset[2].gt.instances if i.instance_id == obj.instance_id).mask
        gt = next(i for i in truth.instances if i.model_id == obj.name).mask
        assert np.count_nonzero(gt & ~mine) <= 0.03 * max(1, gt.sum())


@pytest.mark.slow
def test_the_export_trains_with_nocs_studio_train(tmp_path, labelled):
    """The issue's retraining path: the exported folder is REAL data for ``nocs-studio train``."""
    pytest.importorskip("torch")
    from nocs_studio.cli import main

    sequence, _, objects = labelled
    export_real275(tmp_path / "out", sequence, sequence.camera_to_world, objects)
    config = tmp_path / "c.json"
    config.write_text(json.dumps({"model_overrides": {"min_size": 120, "max_size": 160}, "warmup_steps": 0,
                                  "log_every": 1, "checkpoint_every": 100,
                                  "stages": [{"layers": "all", "lr": 0.01, "steps": 2}]}))
    assert main(["train", "--config", str(config), "--real", str(tmp_path / "out"), "--out", str(tmp_path / "run"),
                 "--threads", "1"]) == 0
    log = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    losses = [e for e in log if "loss" in e]
    assert [e["step"] for e in losses] == [1, 2] and all(np.isfinite(e["loss"]) for e in losses)
    assert all(e["loss_nocs"] > 0 for e in losses)  # the exported coord maps are NOCS targets
    assert (tmp_path / "run" / "model.pt").is_file()
