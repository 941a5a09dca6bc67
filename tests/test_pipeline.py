"""The Predictor: network + fitter end to end, fit failures, batching and loading."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from nocs_studio.categories import CAMERA, is_symmetric
from nocs_studio.errors import DataError
from nocs_studio.geometry import Intrinsics, ObjectPose, backproject_image, rotation_angle_deg, rotation_from_axis_angle
from nocs_studio.model import build_model, save_checkpoint
from nocs_studio.model.inference import ImagePrediction
from nocs_studio.pipeline import Predictor, fit_nocs_pose
from test_model_overfit import INTRINSICS, train_tiny_model

K_SMALL = Intrinsics(60.0, 60.0, 31.5, 23.5, 64, 48)


def _planted_object(rotation, translation, scale):
    """A depth map of a slanted plane and the exact NOCS of each pixel under the given pose."""
    depth = np.full((48, 64), 0.0, np.float32)
    v, u = np.mgrid[0:48, 0:64]
    region = (abs(u - 32) < 14) & (abs(v - 24) < 12)
    depth[region] = (0.7 + 0.002 * (u - 32) + 0.001 * (v - 24))[region]
    points = backproject_image(depth, K_SMALL)
    nocs = (points - translation) @ rotation / scale + 0.5  # inverse of s R (p - 0.5) + t
    return region, np.clip(nocs, 0, 1).astype(np.float32), depth


def test_fit_nocs_pose_recovers_a_known_pose_and_reports_the_fit():
    rotation = rotation_from_axis_angle(np.array([0.3, 1.0, 0.2]), 0.7)
    translation, scale = np.array([0.02, -0.01, 0.72]), 0.5
    mask, nocs, depth = _planted_object(rotation, translation, scale)
    pose, report = fit_nocs_pose(CAMERA, mask, nocs, depth, K_SMALL, rng=0)
    assert report.ok and report.reason == "" and report.num_points == mask.sum()
    assert report.inlier_ratio > 0.99 and report.rms_residual_m < 1e-5
    assert rotation_angle_deg(pose.rotation, rotation) < 0.01
    np.testing.assert_allclose(pose.translation, translation, atol=1e-5)
    assert pose.scale == pytest.approx(scale, rel=1e-4) and pose.class_id == CAMERA
    rows, cols = report.inlier_pixels.T
    assert mask[rows, cols].all() and len(rows) == round(report.inlier_ratio * report.num_points)


def test_fit_failures_give_no_pose_and_a_reason():
    mask, nocs, depth = _planted_object(np.eye(3), np.array([0.0, 0.0, 0.7]), 0.5)
    pose, report = fit_nocs_pose(CAMERA, mask, nocs, np.zeros_like(depth), K_SMALL)
    assert pose is None and not report.ok and "have depth" in report.reason and report.num_points == 0
    flat = np.zeros_like(nocs)
    flat[..., 0] = np.linspace(0, 1, 64)[None, :]  # NOCS on a line: the rotation about it is free
    pose, report = fit_nocs_pose(CAMERA, mask, flat, depth, K_SMALL)
    assert pose is None and not report.ok and "collinear" in report.reason
    assert report.num_points == mask.sum() and len(report.inlier_pixels) == 0

    # through the Predictor: one detection fits, one (no depth under its mask) does not
    predictor = Predictor(build_model("cpu", min_size=48, max_size=64), device="cpu")
    no_depth = mask & False
    no_depth[:5, :5] = True
    prediction = ImagePrediction(
        boxes_xyxy=np.array([[18, 12, 46, 36], [0, 0, 5, 5]], np.float32), class_ids=np.array([CAMERA, 1]),
        scores=np.array([0.9, 0.5], np.float32), masks=np.stack([mask, no_depth]), nocs=np.stack([nocs, nocs]),
    )
    good, bad = predictor.fit(prediction, depth, K_SMALL)
    assert good.pose is not None and good.fit.ok and rotation_angle_deg(good.pose.rotation, np.eye(3)) < 0.01
    assert bad.pose is None and not bad.fit.ok and bad.fit.reason and bad.class_id == 1 and bad.score == 0.5
    np.testing.assert_array_equal(good.box_yxyx, [12, 18, 36, 46])
    predictor.min_score = 0.6
    assert [d.score for d in predictor.fit(prediction, depth, K_SMALL)] == [pytest.approx(0.9)]


def test_predict_batch_matches_single_frames_and_load_checks_the_file(tmp_path):
    torch.manual_seed(0)
    model = build_model("cpu", min_size=48, max_size=64, box_score_thresh=0.0)
    path = tmp_path / "model.pt"
    save_checkpoint(path, model)
    predictor = Predictor.load(path, device="auto", batch_size=2)
    assert predictor.device.type == ("cuda" if torch.cuda.is_available() else "cpu")
    rng = np.random.default_rng(0)
    rgbs = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(3)]
    depths = [np.full((48, 64), 0.8, np.float32) for _ in range(3)]
    batch = predictor.predict_batch(rgbs, depths, K_SMALL)
    assert len(batch) == 3
    single = predictor.predict(rgbs[2], depths[2], K_SMALL)
    assert len(single) == len(batch[2]) > 0
    for a, b in zip(single, batch[2]):
        assert a.class_id == b.class_id and a.score == pytest.approx(b.score, abs=1e-5)
        assert a.mask.shape == (48, 64) and a.nocs_map.shape == (48, 64, 3)
        assert (a.pose is None) == (not a.fit.ok)
    with pytest.raises(ValueError, match="depth"):
        predictor.predict(rgbs[0], np.zeros((10, 10), np.float32), K_SMALL)
    with pytest.raises(DataError, match="preset"):
        Predictor.load(path, preset="paper")
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="bad.pt"):
        Predictor.load(tmp_path / "bad.pt")


@pytest.fixture(scope="module")
def overfit_checkpoint(tmp_path_factory):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # see test_model_overfit.one_thread
    try:
        model, frames = train_tiny_model(seed=0, steps=80, head_lr_factor=3.0)  # the cache key of overfit()
    finally:
        torch.set_num_threads(threads)
    path = tmp_path_factory.mktemp("overfit") / "tiny.pt"
    save_checkpoint(path, model)
    return path, frames


def _errors(pose: ObjectPose, rotation, translation):
    if is_symmetric(pose.class_id):
        degrees = np.degrees(np.arccos(np.clip(pose.rotation[:, 1] @ rotation[:, 1], -1, 1)))
    else:
        degrees = rotation_angle_deg(pose.rotation, rotation)
    return float(degrees), 100 * float(np.linalg.norm(pose.translation - translation))


@pytest.mark.slow
def test_predictor_on_an_overfit_model_gives_poses_within_5_degrees_2_cm(overfit_checkpoint):
    path, frames = overfit_checkpoint
    predictor = Predictor.load(path, device="cpu")
    rgbs = [(f[0].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8) for f in frames]
    results = predictor.predict_batch(rgbs, [f[2] for f in frames], INTRINSICS)
    checked = 0
    for (_, _, _, gt), detections in zip(frames, results):
        for class_id, rotation, translation in gt:
            best = next(d for d in detections if d.class_id == class_id)  # descending scores
            assert best.pose is not None, best.fit.reason
            degrees, cm = _errors(best.pose, rotation, translation)
            assert degrees < 5.0 and cm < 2.0, (class_id, degrees, cm)
            assert best.fit.inlier_ratio > 0.5
            checked += 1
    assert checked == 3
