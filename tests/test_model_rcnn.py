"""The assembled NOCS R-CNN: configs and presets, the head, training targets and inference output."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from nocs_studio.categories import CAMERA, CAN
from nocs_studio.model import PRESETS, ModelConfig, build_model, model_config
from nocs_studio.model.inference import image_tensor, predict
from nocs_studio.model.nocs_head import NocsHead

H, W = 48, 64
TINY = dict(min_size=H, max_size=W)


def _frame(seed: int):
    """An image with two rectangles (camera, can) and their masks / NOCS map."""
    rng = np.random.default_rng(seed)
    image = torch.as_tensor(rng.uniform(0, 1, (3, H, W)), dtype=torch.float32)
    masks = torch.zeros((2, H, W), dtype=torch.uint8)
    masks[0, 8:30, 6:30] = 1
    masks[1, 20:44, 36:60] = 1
    nocs = torch.as_tensor(rng.uniform(0.1, 0.9, (3, H, W)), dtype=torch.float32) * masks.amax(0)
    target = {
        "boxes": torch.tensor([[6.0, 8.0, 30.0, 30.0], [36.0, 20.0, 60.0, 44.0]]),
        "labels": torch.tensor([CAMERA, CAN]),
        "masks": masks,
        "nocs": nocs,
    }
    return image, target


def _losses(model, targets, seed=0):
    torch.manual_seed(seed)  # same proposals sampled in every call
    images = [_frame(i)[0] for i in range(len(targets))]
    return model(images, targets)


def _loss_values(model, targets) -> dict[str, float]:
    return {name: float(value.detach()) for name, value in _losses(model, targets).items()}


def test_presets_and_config_round_trip():
    assert set(PRESETS) == {"paper", "cpu", "cpu-pretrained"}
    paper, cpu = PRESETS["paper"], PRESETS["cpu"]
    assert (paper.backbone, paper.min_size, paper.max_size, paper.nocs_bins, paper.nocs_head_layers) == ("resnet50", 480, 640, 32, 4)
    assert (paper.nocs_head_channels, paper.nocs_norm, paper.box_batch_size_per_image) == (256, "batch", 512)
    assert (cpu.backbone, cpu.backbone_norm, cpu.backbone_stages, cpu.min_size, cpu.max_size) == ("resnet18", "group", 3, 240, 320)
    assert cpu.symmetric_class_ids == (1, 2, 4)
    config = model_config("cpu", nocs_mode="regression", min_size=96)
    assert config.preset == "cpu" and config.nocs_mode == "regression"
    assert ModelConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="unknown model preset"):
        model_config("tiny")
    with pytest.raises(ValueError, match="nocs_mode"):
        model_config("cpu", nocs_mode="soft")
    with pytest.raises(ValueError, match="unknown model config fields"):
        ModelConfig.from_dict({**config.to_dict(), "depth": 3})


def test_paper_preset_is_torchvision_resnet50_fpn_with_the_paper_nocs_head():
    model = build_model("paper")
    assert model.backbone.body.layer4[-1].conv3.out_channels == 2048
    assert isinstance(model.backbone.body.bn1, nn.BatchNorm2d) and model.backbone.out_channels == 256
    branch = model.roi_heads.nocs_head.x
    convs = [m for m in branch.features if isinstance(m, nn.Sequential)]
    assert len(convs) == 4 and all(isinstance(c[1], nn.BatchNorm2d) and c[0].out_channels == 256 for c in convs)
    assert branch.predictor.out_channels == 7 * 32
    assert (model.transform.min_size, model.transform.max_size) == ((480,), 640)
    assert model.rpn._pre_nms_top_n["training"] == 2000 and model.roi_heads.fg_bg_sampler.batch_size_per_image == 512


def test_head_evaluates_exactly_the_selected_class_channels():
    torch.manual_seed(0)
    head = NocsHead(8, channels=16, layers=2, norm="group", num_classes=7, outputs_per_class=5).eval()
    features = torch.randn(4, 8, 14, 14)
    labels = torch.tensor([1, 3, 3, 6])
    out = head(features, labels)
    assert out.shape == (4, 3, 5, 28, 28)
    full = head.y.predictor(head.y.features(features)).view(4, 7, 5, 28, 28)  # the plain 1x1 conv
    assert torch.allclose(out[:, 1], full[torch.arange(4), labels], atol=1e-5)


def test_training_step_has_all_losses_and_trains_the_nocs_head():
    torch.manual_seed(0)
    model = build_model("cpu", **TINY)
    losses = _losses(model, [_frame(0)[1], _frame(1)[1]])
    assert set(losses) == {"loss_classifier", "loss_box_reg", "loss_mask", "loss_objectness", "loss_rpn_box_reg", "loss_nocs"}
    assert all(torch.isfinite(v) for v in losses.values())
    # untrained: about log(32) nats per pixel and axis
    assert 2.0 < float(losses["loss_nocs"].detach()) < 6.0
    sum(losses.values()).backward()
    grad = model.roi_heads.nocs_head.z.predictor.weight.grad
    assert grad is not None and float(grad.abs().sum()) > 0


def test_images_or_instances_without_nocs_labels_add_no_nocs_loss():
    torch.manual_seed(0)
    model = build_model("cpu", **TINY)
    _, target = _frame(0)
    unlabelled = {k: v for k, v in target.items() if k != "nocs"}
    losses = _loss_values(model, [unlabelled])
    assert losses["loss_nocs"] == 0.0 and losses["loss_mask"] > 0
    assert _loss_values(model, [{**target, "has_nocs": torch.tensor(False)}])["loss_nocs"] == 0.0

    # per instance: with the can unlabelled, its NOCS values do not matter; labelled, they do
    other = target["nocs"].clone()
    other[:, target["masks"][1] > 0] = 0.5
    only_camera = torch.tensor([True, False])
    a = _loss_values(model, [{**target, "has_nocs": only_camera}])["loss_nocs"]
    b = _loss_values(model, [{**target, "nocs": other, "has_nocs": only_camera}])["loss_nocs"]
    c = _loss_values(model, [{**target, "nocs": other}])["loss_nocs"]
    d = _loss_values(model, [target])["loss_nocs"]
    assert a > 0 and a == pytest.approx(b, rel=1e-6)
    assert c != pytest.approx(d, rel=1e-4)


def test_inference_returns_nocs_maps_inside_the_masks_at_the_input_resolution():
    torch.manual_seed(0)
    model = build_model("cpu", box_score_thresh=0.0, **TINY).eval()
    image = torch.rand(3, 2 * H, 2 * W)  # twice the network's size: exercises resize and paste
    with torch.no_grad():
        (out,) = model([image])
    n = len(out["scores"])
    assert n > 0
    assert out["masks"].shape == (n, 1, 2 * H, 2 * W) and out["nocs"].shape == (n, 3, 2 * H, 2 * W)
    outside = (out["masks"] <= 0.5).expand_as(out["nocs"])
    assert float(out["nocs"][outside].abs().max()) == 0.0
    assert float(out["nocs"].min()) >= 0.0 and float(out["nocs"].max()) <= 1.0
    inside = ~outside
    assert inside.any()  # (fixed seed) and where the mask is, the map is defined
    assert float(out["nocs"][inside].max()) > 0.0

    rgb = (np.random.default_rng(0).uniform(0, 255, (2 * H, 2 * W, 3))).astype(np.uint8)
    (prediction,) = predict(model, [rgb])
    assert prediction.masks.shape == (len(prediction), 2 * H, 2 * W) and prediction.masks.dtype == bool
    assert prediction.nocs.shape == (len(prediction), 2 * H, 2 * W, 3)
    assert not prediction.nocs[~prediction.masks].any()


def test_depth_as_a_fourth_channel():
    torch.manual_seed(0)
    model = build_model("cpu", input_channels=4, **TINY)
    assert model.backbone.body.conv1.in_channels == 4
    assert model.transform.image_mean[3] == model.config.depth_mean_m
    rgb = np.zeros((H, W, 3), np.uint8)
    depth = np.full((H, W), 0.8, np.float32)
    image = image_tensor(rgb, depth, input_channels=4)
    assert image.shape == (4, H, W) and float(image[3].max()) == pytest.approx(0.8)
    _, target = _frame(0)
    torch.manual_seed(0)
    losses = model([image], [target])
    assert torch.isfinite(losses["loss_nocs"].detach())
    with pytest.raises(ValueError, match="depth"):
        image_tensor(rgb, None, input_channels=4)
    (prediction,) = predict(model, [rgb], [depth])
    assert prediction.nocs.shape[1:] == (H, W, 3)


def test_regression_mode_trains_and_decodes():
    torch.manual_seed(0)
    model = build_model("cpu", nocs_mode="regression", **TINY)
    assert model.roi_heads.nocs_head.x.predictor.out_channels == 7
    _, target = _frame(0)
    losses = _loss_values(model, [target])
    assert np.isfinite(losses["loss_nocs"]) and losses["loss_nocs"] > 0
    model.eval()
    with torch.no_grad():
        (out,) = model([_frame(0)[0]])
    assert out["nocs"].shape[1:] == (3, H, W)


def test_no_detections_give_empty_outputs():
    torch.manual_seed(0)
    model = build_model("cpu", box_score_thresh=1.0, **TINY).eval()  # softmax scores never exceed 1
    with torch.no_grad():
        (out,) = model([torch.rand(3, H, W)])
    assert out["boxes"].shape == (0, 4)
    assert out["masks"].shape == (0, 1, H, W) and out["nocs"].shape == (0, 3, H, W)
    (prediction,) = predict(model, [np.zeros((H, W, 3), np.uint8)])
    assert len(prediction) == 0 and prediction.nocs.shape == (0, H, W, 3)


def test_config_and_presets_import_without_torch():
    import subprocess
    import sys

    code = ("import sys; from nocs_studio.model import PRESETS, ModelConfig, model_config; "
            "model_config('paper'); assert 'torch' not in sys.modules, 'torch was imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
