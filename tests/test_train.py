"""Training: config files, source mixing, augmentation, schedule, exact resume, DDP with 2 gloo processes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from nocs_studio.cli import main
from nocs_studio.errors import DataError
from nocs_studio.train.augment import adjust_colour, rotate_sample
from nocs_studio.train.config import SourceSpec, Stage, TrainConfig, train_config
from nocs_studio.train.curves import chained_validation_curve, plot_learning_curve, read_validation_curve
from nocs_studio.train.data import MixedSources, StepSampler, source_weights
from nocs_studio.train.schedule import is_trainable, learning_rate, stage_at

TINY_MODEL = {"min_size": 120, "max_size": 160}


def _write_config(path: Path, **fields) -> Path:
    data = {"model_overrides": TINY_MODEL, "warmup_steps": 0, "log_every": 1, "checkpoint_every": 100,
            "stages": [{"layers": "all", "lr": 0.01, "steps": 2}, {"layers": "res4+", "lr": 0.002, "steps": 2}]}
    data.update(fields)
    path.write_text(json.dumps(data))
    return path


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_presets_config_files_and_bad_files(tmp_path):
    paper = train_config("paper")
    assert [(s.layers, s.lr, s.steps) for s in paper.stages] == [("heads", 1e-3, 100_000), ("res4+", 1e-4, 30_000),
                                                                  ("all", 1e-5, 270_000)]
    assert (paper.momentum, paper.weight_decay, paper.grad_clip, paper.batch_size) == (0.9, 1e-4, 5.0, 2)
    toml = tmp_path / "run.toml"
    toml.write_text('batch_size = 4\n[[stages]]\nlayers = "all"\nlr = 0.05\nsteps = 10\n'
                    '[[sources]]\npath = "a"\nkind = "real"\nweight = 2.0\n')
    config = train_config("cpu", file=toml, seed=3)
    assert config.batch_size == 4 and config.seed == 3 and config.stages == (Stage("all", 0.05, 10),)
    assert config.sources == (SourceSpec("a", kind="real", weight=2.0),)
    assert TrainConfig.from_dict(config.to_dict()) == config  # round trip (what checkpoints store)
    (tmp_path / "bad.json").write_text("{nope")
    with pytest.raises(DataError, match="bad.json.*JSON"):
        train_config("cpu", file=tmp_path / "bad.json")
    (tmp_path / "typo.json").write_text('{"batch_sise": 2}')
    with pytest.raises(DataError, match="batch_sise"):
        train_config("cpu", file=tmp_path / "typo.json")


def test_schedule_stages_learning_rates_and_frozen_layers():
    config = TrainConfig(stages=(Stage("heads", 1e-3, 10), Stage("res4+", 1e-4, 5), Stage("all", 1e-5, 5)), warmup_steps=4)
    assert [stage_at(config, s) for s in (0, 9, 10, 14, 15, 19, 25)] == [0, 0, 1, 1, 2, 2, 2]
    assert learning_rate(config, 0) == pytest.approx(2.5e-4) and learning_rate(config, 5) == 1e-3
    assert learning_rate(config, 12) == 1e-4 and config.total_steps == 20
    assert not is_trainable("backbone.body.layer3.0.conv1.weight", "heads")
    assert is_trainable("backbone.fpn.inner_blocks.0.0.weight", "heads") and is_trainable("rpn.head.conv.0.0.weight", "heads")
    assert is_trainable("backbone.body.layer3.0.conv1.weight", "res4+")
    assert not is_trainable("backbone.body.layer2.0.conv1.weight", "res4+")
    assert is_trainable("backbone.body.conv1.weight", "all")


def test_frozen_batchnorm_layers_keep_their_statistics():
    from nocs_studio.model import build_model
    from nocs_studio.train.schedule import set_trainable

    model = build_model("cpu", backbone_norm="batch", **TINY_MODEL).train()
    set_trainable(model, "heads")
    assert not model.backbone.body.bn1.training and not model.backbone.body.layer3[0].bn1.training
    assert not model.backbone.body.conv1.weight.requires_grad and model.rpn.head.conv[0][0].weight.requires_grad
    set_trainable(model, "res4+")
    assert model.backbone.body.layer3[0].bn1.training and not model.backbone.body.layer2[0].bn1.training
    set_trainable(model, "all")
    assert model.backbone.body.bn1.training and model.backbone.body.conv1.weight.requires_grad


def test_source_weights_default_to_3_1_1_over_the_kinds_given():
    specs = (SourceSpec("c1"), SourceSpec("c2"), SourceSpec("r", kind="real"), SourceSpec("m", kind="coco"))
    np.testing.assert_allclose(source_weights(specs, [100, 300, 50, 10]), np.array([0.75, 2.25, 1, 1]) / 5)
    np.testing.assert_allclose(source_weights(specs[2:3] + specs[:1], [5, 5]), [0.25, 0.75])
    explicit = (SourceSpec("c"), SourceSpec("r", kind="real", weight=3.0))
    np.testing.assert_allclose(source_weights(explicit, [1, 1]), [0.5, 0.5])
    sampler = StepSampler(start_step=2, end_step=4, batch_size=2, rank=1, world_size=2)
    assert list(sampler) == [10, 11, 14, 15]  # step 2 and 3 of rank 1: disjoint from rank 0's 8, 9, 12, 13


def test_rotation_moves_image_masks_nocs_and_depth_together():
    rgb = np.zeros((40, 60, 3), np.uint8)
    masks = np.zeros((2, 40, 60), bool)
    masks[0, 5:15, 5:20] = True
    masks[1, 20:35, 30:55] = True
    nocs = np.zeros((40, 60, 3), np.float32)
    nocs[masks[0]] = (0.2, 0.4, 0.6)
    nocs[masks[1]] = (0.9, 0.1, 0.5)
    depth = np.where(masks.any(0), 0.7, 0.0).astype(np.float32)
    rgb[masks[1]] = 200
    out_rgb, out_masks, out_nocs, out_depth = rotate_sample(rgb, masks, nocs, depth, 5.0)
    for k, value in enumerate([(0.2, 0.4, 0.6), (0.9, 0.1, 0.5)]):
        assert abs(int(out_masks[k].sum()) - int(masks[k].sum())) < 0.1 * masks[k].sum()
        np.testing.assert_allclose(out_nocs[out_masks[k]], np.tile(value, (out_masks[k].sum(), 1)))  # never blended
        assert (out_depth[out_masks[k]] == np.float32(0.7)).all()
    assert (out_nocs[~out_masks.any(0)] == 0).all() and (out_depth[~out_masks.any(0)] == 0).all()
    assert out_rgb[out_masks[1]].mean() > 150 and not np.array_equal(out_masks, masks)
    # counter-clockwise (OpenCV): a pixel right of the centre moves up
    dot = np.zeros((1, 41, 41), bool)
    dot[0, 20, 35] = True
    moved = rotate_sample(np.zeros((41, 41, 3), np.uint8), dot, None, None, 5.0)[1][0]
    rows, _ = np.nonzero(moved)
    assert rows.mean() < 20
    np.testing.assert_array_equal(adjust_colour(np.array([[[255, 64, 0]]], np.uint8), 1.0, 0.8), [[[204, 51, 0]]])
    assert adjust_colour(np.array([[[64]]], np.uint8), 0.8, 1.0)[0, 0, 0] == round(255 * (64 / 255) ** 0.8)


def test_mixed_sources_are_deterministic_per_index_and_skip_nocs_for_coco(tiny_camera_dataset):
    config = TrainConfig(stages=(Stage("all", 0.01, 1),), sources=(SourceSpec(str(tiny_camera_dataset)),
                                                                    SourceSpec(str(tiny_camera_dataset), kind="coco", nocs=False)))
    data = MixedSources(config)
    kinds = set()
    for index in range(12):
        image, target = data[index]
        again_image, again_target = data[index]
        assert torch.equal(image, again_image) and torch.equal(target["masks"], again_target["masks"])
        source = data.locate(index)[0]
        kinds.add(source)
        assert ("nocs" in target) == (source == 0)
        assert image.shape == (3, 120, 160) and target["masks"].shape[1:] == (120, 160)
        assert (target["labels"] > 0).all() and len(target["boxes"]) == len(target["labels"])
    assert kinds == {0, 1}


def _weights(path: Path) -> dict:
    return torch.load(path, weights_only=True)["state_dict"]


@pytest.mark.slow
def test_resume_continues_exactly(tiny_camera_dataset, tmp_path, one_thread):
    config = _write_config(tmp_path / "c.json")
    common = ["train", "--config", str(config), "--camera", str(tiny_camera_dataset), "--threads", "1"]
    assert main(common + ["--out", str(tmp_path / "straight")]) == 0
    assert main(common + ["--out", str(tmp_path / "chunked"), "--until", "3"]) == 0  # crosses the stage change
    payload = torch.load(tmp_path / "chunked" / "checkpoint.pt", weights_only=True)  # RNG states are tensors
    training = payload["extra"]["training"]
    assert training["step"] == 3 and isinstance(training["rng"]["torch"], torch.Tensor)
    assert training["sampler"]["samples_drawn"] == 6 and "state" in training["optimizer"]
    assert not (tmp_path / "chunked" / "model.pt").exists()
    assert main(common + ["--out", str(tmp_path / "chunked"), "--resume"]) == 0
    straight, resumed = _weights(tmp_path / "straight" / "model.pt"), _weights(tmp_path / "chunked" / "model.pt")
    for name, tensor in straight.items():
        assert torch.equal(tensor, resumed[name]), name
    log = [json.loads(line) for line in (tmp_path / "chunked" / "train_log.jsonl").read_text().splitlines()]
    assert [e["step"] for e in log if "loss" in e] == [1, 2, 3, 4]  # one line per step, none repeated
    assert [(e["step"], e["event"]) for e in log if "event" in e] == [(0, "start"), (3, "resume")]
    straight_log = [json.loads(line) for line in (tmp_path / "straight" / "train_log.jsonl").read_text().splitlines()]
    assert [e["loss"] for e in log if "loss" in e] == [e["loss"] for e in straight_log if "loss" in e]


@pytest.mark.slow
def test_training_mixes_a_masks_only_source_and_logs_validation_map(tiny_camera_dataset, tmp_path, one_thread):
    config = _write_config(tmp_path / "c.json", stages=[{"layers": "all", "lr": 0.01, "steps": 2}], val_every=1, val_frames=2)
    # a masks-only (COCO-style) source joins the batches: they train without the NOCS loss
    assert main(["train", "--config", str(config), "--camera", str(tiny_camera_dataset), "--coco", str(tiny_camera_dataset),
                 "--batch-size", "3", "--val", str(tiny_camera_dataset), "--out", str(tmp_path / "run"), "--threads", "1"]) == 0
    log = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    val = [e for e in log if e.get("event") == "val"]
    assert [e["step"] for e in val] == [1, 2]
    assert all(set(e) >= {"3D50", "5deg5cm", "10deg5cm"} for e in val)
    assert read_validation_curve(tmp_path / "run" / "train_log.jsonl")["3D50"] == [(1, val[0]["3D50"]), (2, val[1]["3D50"])]
    assert (tmp_path / "run" / "learning_curve.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["predict", str(tiny_camera_dataset), "--model", str(tmp_path / "run" / "model.pt"),
                 "--out", str(tmp_path / "res"), "--limit", "1"]) == 0  # the exported weights load for inference


def test_resume_without_a_checkpoint_is_a_clear_error(tiny_camera_dataset, tmp_path, capsys):
    config = _write_config(tmp_path / "c.json")
    assert main(["train", "--config", str(config), "--camera", str(tiny_camera_dataset), "--out", str(tmp_path / "none"),
                 "--resume"]) == 2
    assert "checkpoint" in capsys.readouterr().err
    assert main(["train", "--config", str(config), "--out", str(tmp_path / "none")]) == 2
    assert "no training data" in capsys.readouterr().err


@pytest.mark.slow
def test_two_process_ddp_step_on_cpu_with_gloo(tiny_camera_dataset, tmp_path):
    config = _write_config(tmp_path / "c.json", stages=[{"layers": "all", "lr": 0.01, "steps": 2}])
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node=2",
               "-m", "nocs_studio.cli", "train", "--config", str(config), "--camera", str(tiny_camera_dataset),
               "--out", str(tmp_path / "ddp"), "--threads", "1", "--device", "cpu"]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    training = torch.load(tmp_path / "ddp" / "checkpoint.pt", weights_only=True)["extra"]["training"]
    assert training["step"] == 2 and training["sampler"]["world_size"] == 2 and training["sampler"]["samples_drawn"] == 8
    log = [json.loads(line) for line in (tmp_path / "ddp" / "train_log.jsonl").read_text().splitlines()]
    assert log[0]["world_size"] == 2 and [e["step"] for e in log if "loss" in e] == [1, 2]
    # resuming with another process count would draw other samples: refused
    assert main(["train", "--config", str(config), "--camera", str(tiny_camera_dataset), "--out",
                 str(tmp_path / "ddp"), "--resume"]) == 2


def test_initial_weights_from_checkpoints_and_torchvision_files(tmp_path):
    from nocs_studio.model import build_model, save_checkpoint
    from nocs_studio.train.init_weights import load_initial_weights

    torch.manual_seed(1)
    source = build_model("cpu", **TINY_MODEL)
    save_checkpoint(tmp_path / "ours.pt", source)
    torch.manual_seed(2)
    target = build_model("cpu", **TINY_MODEL)
    counts = load_initial_weights(target, tmp_path / "ours.pt")
    assert counts["loaded"] == counts["model_tensors"] and counts["skipped_shape"] == 0
    assert all(torch.equal(v, target.state_dict()[k]) for k, v in source.state_dict().items())

    # a torchvision Mask R-CNN file: same names, COCO-sized (91 class) predictors stay as they are
    coco = dict(source.state_dict())
    coco["roi_heads.box_predictor.cls_score.weight"] = torch.zeros(91, coco["roi_heads.box_predictor.cls_score.weight"].shape[1])
    torch.save(coco, tmp_path / "maskrcnn_coco.pth")
    torch.manual_seed(3)
    fresh = build_model("cpu", **TINY_MODEL)
    before = fresh.roi_heads.box_predictor.cls_score.weight.clone()
    counts = load_initial_weights(fresh, tmp_path / "maskrcnn_coco.pth")
    assert counts["skipped_shape"] == 1 and counts["loaded"] == counts["model_tensors"] - 1
    assert torch.equal(fresh.roi_heads.box_predictor.cls_score.weight, before)
    assert torch.equal(fresh.backbone.fpn.inner_blocks[0][0].weight, source.backbone.fpn.inner_blocks[0][0].weight)

    # a bare ResNet file (ImageNet weights) goes into the backbone body
    body = {k: v + 1 for k, v in source.backbone.body.state_dict().items()}
    torch.save(body, tmp_path / "resnet.pth")
    counts = load_initial_weights(fresh, tmp_path / "resnet.pth")
    assert counts["loaded"] == len(body) and torch.equal(fresh.backbone.body.conv1.weight, body["conv1.weight"])

    torch.save({"something.else": torch.zeros(2)}, tmp_path / "other.pth")
    with pytest.raises(DataError, match="none of its tensors"):
        load_initial_weights(fresh, tmp_path / "other.pth")
    (tmp_path / "junk.pth").write_bytes(b"junk")
    with pytest.raises(DataError, match="junk.pth"):
        load_initial_weights(fresh, tmp_path / "junk.pth")


def test_a_continued_run_extends_the_learning_curve(tmp_path):
    def log(path, lines):
        path.write_text("".join(json.dumps(line) + "\n" for line in lines), encoding="utf-8")
        return path

    first = log(tmp_path / "a.jsonl", [{"step": 500, "event": "val", "3D50": 10.0}, {"step": 1000, "loss": 1.0},
                                       {"step": 1000, "event": "val", "3D50": 20.0}])
    second = log(tmp_path / "b.jsonl", [{"step": 0, "event": "start"}, {"step": 500, "event": "val", "3D50": 30.0},
                                        {"step": 600, "loss": 0.5}])
    curve, starts = chained_validation_curve([first, second])
    assert curve["3D50"] == [(500, 10.0), (1000, 20.0), (1500, 30.0)] and starts == [0, 1000]
    png = plot_learning_curve([first, second], tmp_path / "curve.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
