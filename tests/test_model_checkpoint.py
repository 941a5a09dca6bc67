"""Model checkpoints: round trip, and clear errors for other presets, bad weights and corrupt files."""

from __future__ import annotations

import io

import pytest
import torch
from nocs_studio.errors import DataError
from nocs_studio.model import build_model, load_checkpoint, load_weights_into, read_checkpoint, save_checkpoint
from nocs_studio.model.checkpoint import CHECKPOINT_FORMAT

TINY = dict(min_size=48, max_size=64)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    torch.manual_seed(0)
    model = build_model("cpu", box_score_thresh=0.0, **TINY).eval()
    path = tmp_path_factory.mktemp("ckpt") / "model.pt"
    save_checkpoint(path, model, extra={"step": 7, "note": "test"})
    return model, path


def test_round_trip_restores_weights_config_and_outputs(saved):
    model, path = saved
    # the cpu preset is sized to ship in the package (the limit: 25 MiB)
    assert path.stat().st_size < 25 * 2**20
    payload = torch.load(path, weights_only=True)  # plain data only: loads without trusting the file
    assert payload["format"] == CHECKPOINT_FORMAT and payload["config"]["preset"] == "cpu"
    loaded = load_checkpoint(path, preset="cpu")
    assert loaded.config == model.config and loaded.class_names == model.config.class_names
    assert loaded.extra == {"step": 7, "note": "test"}
    assert not loaded.model.training
    for name, tensor in model.state_dict().items():
        assert torch.equal(tensor, loaded.model.state_dict()[name]), name
    image = torch.rand(3, 48, 64, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        (a,), (b,) = model([image]), loaded.model([image])
    assert len(a["scores"]) > 0
    for key in ("boxes", "labels", "scores", "masks", "nocs"):
        assert torch.equal(a[key], b[key]), key
    # into an existing model of the same config
    other = build_model(model.config)
    assert load_weights_into(other, path) == {"step": 7, "note": "test"}
    assert torch.equal(other.roi_heads.nocs_head.x.predictor.weight, model.roi_heads.nocs_head.x.predictor.weight)


def test_saving_is_atomic_and_leaves_no_temp_files(saved, tmp_path):
    model, _ = saved
    path = tmp_path / "sub" / "m.pt"
    save_checkpoint(path, model)
    save_checkpoint(path, model)  # overwrite in place
    assert sorted(p.name for p in path.parent.iterdir()) == ["m.pt"]
    with pytest.raises(ValueError, match="ModelConfig"):
        save_checkpoint(tmp_path / "x.pt", torch.nn.Linear(2, 2))


def test_another_preset_is_a_clear_error(saved):
    model, path = saved
    with pytest.raises(DataError, match=r"model\.pt: config\.preset: checkpoint is for the 'cpu' preset, expected 'paper'"):
        load_checkpoint(path, preset="paper")
    with pytest.raises(DataError, match="config.preset: checkpoint is for the 'cpu' preset, the model is 'paper'"):
        load_weights_into(build_model("paper"), path)
    regression = build_model("cpu", nocs_mode="regression", **TINY)  # same preset, other head shape
    with pytest.raises(DataError, match="state_dict: weights do not fit the model config: .*wrong shape"):
        load_weights_into(regression, path)


def test_weights_that_do_not_fit_the_config(saved, tmp_path):
    model, path = saved
    payload = torch.load(path, weights_only=True)
    payload["config"]["nocs_head_channels"] = 32  # config says 32 channels, weights have 64
    bad = tmp_path / "bad.pt"
    torch.save(payload, bad)
    with pytest.raises(DataError, match=r"bad\.pt: state_dict: weights do not fit the model config: .*wrong shape"):
        load_checkpoint(bad)
    del payload["state_dict"]["roi_heads.nocs_head.x.predictor.bias"]
    payload["config"]["nocs_head_channels"] = 64
    torch.save(payload, bad)
    with pytest.raises(DataError, match="1 missing"):
        load_checkpoint(bad)


class _NotPlainData:
    pass


@pytest.mark.parametrize("case", ["random", "truncated", "empty", "unsafe", "not_a_checkpoint", "bad_config", "missing"])
def test_corrupt_or_foreign_files_are_clear_errors(saved, tmp_path, case):
    _, path = saved
    target = tmp_path / f"{case}.pt"
    data = path.read_bytes()
    if case == "random":
        target.write_bytes(bytes(range(256)) * 10)
    elif case == "truncated":
        target.write_bytes(data[: len(data) // 2])
    elif case == "empty":
        target.write_bytes(b"")
    elif case == "unsafe":  # an object weights_only refuses to build
        buffer = io.BytesIO()
        torch.save({"format": CHECKPOINT_FORMAT, "obj": _NotPlainData()}, buffer)
        target.write_bytes(buffer.getvalue())
    elif case == "not_a_checkpoint":
        torch.save({"weights": torch.zeros(3)}, target)
    elif case == "bad_config":
        payload = torch.load(path, weights_only=True)
        payload["config"]["backbone"] = "vgg"
        torch.save(payload, target)
    expected = {
        "random": "not a readable model checkpoint",
        "truncated": "not a readable model checkpoint",
        "empty": "not a readable model checkpoint",
        "unsafe": "not a readable model checkpoint",
        "not_a_checkpoint": "format: not a NOCS Studio model checkpoint",
        "bad_config": "config: invalid model config: backbone must be one of",
        "missing": "no such checkpoint file",
    }[case]
    with pytest.raises(DataError, match=expected) as info:
        read_checkpoint(target)
    assert str(target) in str(info.value) and "\n" not in str(info.value)
