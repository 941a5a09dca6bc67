"""``nocs-studio predict``: oracle, network and ICP methods over a generated dataset, scored by eval."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from nocs_studio.baselines.icp import icp_pose
from nocs_studio.categories import SYMMETRIC_CLASS_IDS
from nocs_studio.cli import main
from nocs_studio.evaluate import evaluate
from nocs_studio.io.dataset import open_nocs_dataset
from nocs_studio.io.results import load_results_dir
from nocs_studio.model import build_model, save_checkpoint


@pytest.fixture(scope="module")
def random_checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "random.pt"
    save_checkpoint(path, build_model("cpu", box_score_thresh=0.0, box_detections_per_img=5))
    return path


def _gt_objects(root):
    dataset = open_nocs_dataset(root, gts_dir=root / "gts")
    return dataset, [len([i for i in f.gt.objects() if i.pose is not None]) for f in dataset]


def test_oracle_results_carry_the_gt_and_score_near_perfect(tiny_camera_dataset, tmp_path, capsys):
    out = tmp_path / "oracle"
    assert main(["predict", str(tiny_camera_dataset), "--method", "oracle", "--out", str(out)]) == 0
    assert "wrote 4 results pickles" in capsys.readouterr().err
    dataset, counts = _gt_objects(tiny_camera_dataset)
    results = load_results_dir(out)
    assert [p.name for p in sorted(out.glob("*.pkl"))] == [f"results_val_00000_{i:04d}.pkl" for i in range(4)]
    assert [p.name for p in sorted((out / "detections").iterdir())] == [f"00000_{i:04d}.json" for i in range(4)]
    for result, record, count in zip(results, dataset.records, counts):
        assert len(result.gt_class_ids) == count > 0
        assert result.image_path.endswith(record.frame_id.split("/", 1)[1])  # camera/val/00000/0000
        assert len(result.pred_class_ids) == count  # one fit per GT object
        np.testing.assert_array_equal(np.sort(result.pred_class_ids), np.sort(result.gt_class_ids))
    mean = evaluate(results, protocol="exact").metrics()["mean"]
    assert mean["3D50"] > 95 and mean["10deg5cm"] > 90, mean


def test_network_results_are_written_for_eval_with_limit(tiny_camera_dataset, random_checkpoint, tmp_path):
    out = tmp_path / "nocs"
    code = main(["predict", str(tiny_camera_dataset / "camera" / "val"), "--model", str(random_checkpoint),
                 "--out", str(out), "--limit", "3", "--threads", "1", "--device", "cpu", "--batch-size", "2"])
    assert code == 0
    results = load_results_dir(out)
    assert len(results) == 3
    _, counts = _gt_objects(tiny_camera_dataset)
    assert [len(r.gt_class_ids) for r in results] == counts[:3]  # GT found next to the split folder
    assert all(np.all(r.pred_rts[:, 3] == [0, 0, 0, 1]) for r in results)
    assert sum(len(r.pred_class_ids) for r in results) > 0  # random weights, threshold 0: some fits work
    assert main(["eval", str(out)]) == 0


def test_bad_inputs_are_one_line_errors(tiny_camera_dataset, tmp_path, capsys):
    (tmp_path / "bad.pt").write_bytes(b"junk")
    assert main(["predict", str(tiny_camera_dataset), "--model", str(tmp_path / "bad.pt"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "bad.pt" in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "x").exists()
    assert main(["predict", str(tmp_path / "nowhere"), "--method", "oracle", "--out", str(tmp_path / "x")]) == 2
    assert main(["predict", str(tiny_camera_dataset), "--method", "oracle", "--gt-masks", "--out", str(tmp_path / "x")]) == 2
    assert "icp-baseline only" in capsys.readouterr().err


def test_icp_baseline_on_gt_masks_needs_no_model_and_keeps_the_gt_classes(tiny_camera_dataset, tmp_path):
    out = tmp_path / "icp"
    assert main(["predict", str(tiny_camera_dataset), "--method", "icp-baseline", "--gt-masks", "--out", str(out)]) == 0
    _, counts = _gt_objects(tiny_camera_dataset)
    results = load_results_dir(out)
    assert [len(r.pred_class_ids) for r in results] == counts
    for result in results:  # every GT object got a pose near it (the centroid start, then ICP)
        np.testing.assert_array_equal(np.sort(result.pred_class_ids), np.sort(result.gt_class_ids))
        for class_id, rt in zip(result.pred_class_ids, result.pred_rts):
            same = result.gt_rts[result.gt_class_ids == class_id]
            sizes = np.cbrt(np.abs(np.linalg.det(same[:, :3, :3])))  # the GT scales (box diagonals)
            # within 15 cm, or within its own size (a random laptop model fits a large laptop loosely)
            assert np.min(np.linalg.norm(same[:, :3, 3] - rt[:3, 3], axis=1) - np.maximum(0.15, sizes)) < 0


def test_icp_to_the_true_model_recovers_position_scale_and_axis(tiny_camera_dataset):
    """With the object's own model (not a random one), ICP of the GT-masked depth finds the pose
    of the symmetric objects (whose yaw the upright initialisation cannot get wrong)."""
    dataset, _ = _gt_objects(tiny_camera_dataset)
    checked = 0
    for frame in dataset:
        for inst in frame.gt.objects():
            # big enough to fit at 160x120 with a real sensor's holes and occlusion bands in their depth
            if inst.class_id not in SYMMETRIC_CLASS_IDS or inst.mask.sum() < 400:
                continue
            instance_id = int(inst.model_id.rsplit("_", 1)[1])  # e.g. 02880940/bowl_00198
            pose, report = icp_pose(inst.class_id, inst.mask, frame.depth_m, frame.intrinsics, instance_id=instance_id)
            assert report.ok and report.inlier_ratio > 0.9
            axis_deg = np.degrees(np.arccos(np.clip(pose.rotation[:, 1] @ inst.pose.rotation[:, 1], -1, 1)))
            assert np.linalg.norm(pose.translation - inst.pose.translation) < 0.015
            assert abs(pose.scale / inst.pose.scale - 1) < 0.1 and axis_deg < 5, (inst.model_id, axis_deg)
            checked += 1
    assert checked >= 3
