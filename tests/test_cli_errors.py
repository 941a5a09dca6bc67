"""Bad outputs, devices and inputs: one line naming the path or value, exit 2, no traceback, nothing overwritten."""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
from nocs_studio.cli import main
from nocs_studio.io.results import load_result, result_to_dict

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "results"


def _one_line_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if line.strip() and "%|" not in line]  # progress bars aside
    assert len(lines) == 1, err
    assert "Traceback" not in err and all(n in lines[0] for n in needles), lines[0]
    return lines[0]


@pytest.fixture
def a_file(tmp_path):
    path = tmp_path / "occupied"
    path.write_text("keep me\n")
    return path


@pytest.mark.parametrize("command", [
    ["generate", "{out}", "--split", "val", "--count", "1", "--scale", "0.25"],
    ["generate", "{out}", "--sequence", "--split", "test", "--count", "1", "--frames", "2", "--scale", "0.25"],
    ["gt-poses", "{camera}/camera/val", "--out", "{out}"],
    ["eval", str(EXAMPLES), "--json", "{out}/e.json"],
    ["eval", str(EXAMPLES), "--plots", "{out}"],
])
def test_an_output_inside_a_file_is_one_line_and_the_file_is_kept(command, a_file, tiny_camera_dataset, capsys):
    out = a_file / "sub" if "generate" in command or "{out}/e.json" in command else a_file
    argv = [part.replace("{out}", str(out)).replace("{camera}", str(tiny_camera_dataset)) for part in command]
    assert main(argv) == 2
    _one_line_error(capsys, str(a_file))
    assert a_file.read_text() == "keep me\n"


def test_predict_out_inside_a_file_is_one_line(tiny_camera_dataset, a_file, capsys):
    assert main(["predict", str(tiny_camera_dataset), "--method", "oracle", "--out", str(a_file / "sub")]) == 2
    _one_line_error(capsys, str(a_file))
    assert a_file.read_text() == "keep me\n"


@pytest.mark.parametrize("device, needle", [("bogus", "unknown torch device 'bogus'"), ("cuda:7", "cuda:7"),
                                            ("cuda", "cuda")])
def test_a_device_that_does_not_exist_is_one_line(device, needle, tiny_camera_dataset, tmp_path, capsys):
    import torch

    if device.startswith("cuda") and torch.cuda.device_count() > 7:
        pytest.skip("this machine has that device")
    if device == "cuda" and torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    out = tmp_path / "out"
    assert main(["predict", str(tiny_camera_dataset), "--out", str(out), "--device", device]) == 2
    _one_line_error(capsys, needle)
    assert not out.exists()


def _write(path, data: dict) -> None:
    path.write_bytes(pickle.dumps(data))


@pytest.mark.parametrize("field, value, needle", [
    ("pred_scales", -1.0, "NOCS extents must be positive"),
    ("gt_scales", 0.0, "NOCS extents must be positive"),
    ("pred_scales", 1e300, "NOCS extents must be positive"),
    ("pred_RTs", 1e300, "m from the camera"),
    ("gt_RTs", 1e-9, "has scale"),
])
def test_eval_refuses_absurd_scales_and_poses_naming_file_and_field(field, value, needle, tmp_path, capsys):
    data = result_to_dict(load_result(EXAMPLES / "results_example_0000.pkl"))
    if field.endswith("scales"):
        data[field] = np.array(data[field], dtype=np.float64)
        data[field][0, 1] = value
    elif value > 1:
        data[field] = np.array(data[field])
        data[field][0, :3, 3] = value
    else:
        data[field] = np.array(data[field])
        data[field][0, :3, :3] *= value
    folder = tmp_path / "results"
    folder.mkdir()
    _write(folder / "results_bad.pkl", data)
    assert main(["eval", str(folder)]) == 2
    _one_line_error(capsys, "results_bad.pkl", field, needle)


def test_a_tiny_pickle_cannot_build_a_huge_set(tmp_path, capsys):
    folder = tmp_path / "results"
    folder.mkdir()
    bomb = b"c__builtin__\nset\n(c__builtin__\nrange\n(I100000000\ntRtR."  # set(range(10**8)) in 42 bytes
    (folder / "results_bomb.pkl").write_bytes(bomb)
    assert main(["eval", str(folder)]) == 2
    _one_line_error(capsys, "results_bomb.pkl", "range of more than")


def test_train_resume_refuses_options_that_disagree_with_the_checkpoint(tiny_camera_dataset, tmp_path, capsys):
    import json

    from test_train import TINY_MODEL

    config = tmp_path / "c.json"
    config.write_text(json.dumps({"model_overrides": TINY_MODEL, "warmup_steps": 0, "checkpoint_every": 100,
                                  "stages": [{"layers": "all", "lr": 0.01, "steps": 2}]}))
    run = ["train", "--config", str(config), "--camera", str(tiny_camera_dataset), "--out", str(tmp_path / "run"),
           "--threads", "1"]
    assert main(run + ["--until", "1"]) == 0
    capsys.readouterr()
    for extra, field in ((["--seed", "3"], "seed"), (["--preset", "paper"], "preset")):
        assert main(run + ["--resume", *extra]) == 2
        _one_line_error(capsys, "--resume continues the run", field)
    assert main(["train", "--out", str(tmp_path / "run"), "--resume", "--camera", str(tmp_path)]) == 2
    _one_line_error(capsys, "sources")
    assert main(run + ["--resume"]) == 0  # the run's own options: it continues


def test_predict_says_which_frames_of_an_rgbd_folder_it_skips(tmp_path, capsys):
    import cv2

    folder = tmp_path / "scan"
    (folder / "color").mkdir(parents=True)
    (folder / "depth").mkdir()
    rgb = np.zeros((24, 32, 3), np.uint8)
    for name in ("a", "b", "c"):
        cv2.imwrite(str(folder / "color" / f"{name}.png"), rgb)
    for name in ("a", "d"):
        cv2.imwrite(str(folder / "depth" / f"{name}.png"), np.full((24, 32), 900, np.uint16))
    (folder / "intrinsics.json").write_text('{"fx": 30, "fy": 30, "cx": 16, "cy": 12}')
    assert main(["predict", str(folder), "--out", str(tmp_path / "out"), "--device", "cpu"]) == 0
    err = capsys.readouterr().err
    assert "skipped 2 with colour but no depth (b, c); 1 with depth but no colour (d)" in err
    assert [p.name for p in (tmp_path / "out" / "detections").iterdir()] == ["a.json"]
    shutil.rmtree(folder)


def test_init_weights_from_another_presets_checkpoint_is_one_line(tiny_camera_dataset, tmp_path, capsys):
    import json

    from nocs_studio.model import build_model, save_checkpoint
    from test_train import TINY_MODEL

    save_checkpoint(tmp_path / "pretrained.pt", build_model("cpu-pretrained", **TINY_MODEL))
    config = tmp_path / "c.json"
    config.write_text(json.dumps({"model_overrides": TINY_MODEL, "stages": [{"layers": "all", "lr": 0.01, "steps": 1}]}))
    out = tmp_path / "run"
    assert main(["train", "--config", str(config), "--camera", str(tiny_camera_dataset), "--out", str(out),
                 "--init-weights", str(tmp_path / "pretrained.pt")]) == 2
    _one_line_error(capsys, "pretrained.pt", "'cpu-pretrained' preset", "this run trains 'cpu'")
    assert not (out / "model.pt").exists()


@pytest.mark.parametrize("u, v", [("nan", "nan"), ("inf", "3"), ("2", "inf")])
def test_annotate_click_at_a_non_finite_pixel_is_one_line(u, v, tmp_path, capsys):
    assert main(["annotate", str(tmp_path), "--project", str(tmp_path / "p"), "--click", "0", u, v, "bottle"]) == 2
    _one_line_error(capsys, "must be finite pixel coordinates")
    assert not (tmp_path / "p").exists()
