"""The Predictor: network + fitter end to end, fit failures, batching and loading."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from nocs_studio.categories import CAMERA, is_symmetric
from nocs_studio.errors import DataError
from nocs_studio.geometry import Intrinsics, ObjectPose, backproject_image, rotation_angle_deg, rotation_from_axis_angle
from nocs_studio.model import build_model, save_checkpoint
from nocs_studio.detection import Detection
from nocs_studio.model.inference import ImagePrediction, image_tensor, predict, to_image_predictions
from nocs_studio.pipeline import PREDICTED_NOCS_FIT, Predictor, fit_nocs_pose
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
    prediction = ImagePrediction.from_full(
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


def test_fitting_a_window_gives_the_fit_of_the_full_mask():
    rotation = rotation_from_axis_angle(np.array([0.2, -1.0, 0.4]), 1.1)
    mask, nocs, depth = _planted_object(rotation, np.array([0.01, 0.02, 0.7]), 0.4)
    mask[20:23, 30:33] = False  # a hole: window pixels off the mask must stay out
    nocs = np.where(mask[..., None], nocs, 0).astype(np.float32)
    full_pose, full = fit_nocs_pose(CAMERA, mask, nocs, depth, K_SMALL, rng=3)
    window = (slice(10, 40), slice(15, 50))
    pose, report = fit_nocs_pose(CAMERA, mask[window], nocs[window], depth, K_SMALL, rng=3, offset=(10, 15))
    assert report.ok and report.num_points == full.num_points == mask.sum()
    np.testing.assert_array_equal(pose.rt, full_pose.rt)
    np.testing.assert_array_equal(report.inlier_pixels, full.inlier_pixels)  # image pixels, not window ones
    assert mask[tuple(report.inlier_pixels.T)].all()
    with pytest.raises(ValueError, match="does not fit"):
        fit_nocs_pose(CAMERA, mask[window], nocs[window], depth, K_SMALL, offset=(30, 15))
    with pytest.raises(ValueError, match="does not match"):
        fit_nocs_pose(CAMERA, mask[window], nocs, depth, K_SMALL, offset=(10, 15))


def test_detections_keep_crops_and_expand_the_full_maps_on_demand():
    rotation = rotation_from_axis_angle(np.array([1.0, 0.5, 0.0]), 0.4)
    mask, nocs, depth = _planted_object(rotation, np.array([0.0, 0.0, 0.7]), 0.5)
    nocs = np.where(mask[..., None], nocs, 0).astype(np.float32)
    prediction = ImagePrediction.from_full(np.array([[18, 12, 46, 36]], np.float32), np.array([CAMERA]),
                                           np.array([0.9], np.float32), mask[None], nocs[None])
    (crop,) = prediction.crops
    assert crop.offset == (13, 19) and crop.mask.shape == (23, 27) and crop.mask.all()  # the mask's bounding box
    predictor = Predictor(build_model("cpu", min_size=48, max_size=64), device="cpu")
    (detection,) = predictor.fit(prediction, depth, K_SMALL)
    assert "mask" not in vars(detection) and "nocs_map" not in vars(detection)  # not expanded by the fit
    assert detection.crop is crop
    np.testing.assert_array_equal(detection.mask, mask)
    np.testing.assert_array_equal(detection.nocs_map, nocs)
    assert detection.nocs_map.dtype == np.float32 and detection.mask.dtype == bool
    assert detection.mask is detection.mask  # expanded once
    rng = np.random.default_rng(predictor.seed)  # Predictor.fit: one generator per frame, seeded
    # the Predictor fits a network's NOCS maps with PREDICTED_NOCS_FIT (not fit_similarity's own defaults)
    full_pose, _ = fit_nocs_pose(CAMERA, mask, nocs, depth, K_SMALL, rng=rng, fit_options=PREDICTED_NOCS_FIT)
    np.testing.assert_array_equal(detection.pose.rt, full_pose.rt)
    with pytest.raises(AttributeError, match="immutable"):
        detection.score = 1.0

    # built from full maps (the oracle, the ICP baseline), a detection gives them back as they are
    made = Detection(CAMERA, 0.5, detection.box_xyxy, mask, nocs, None, detection.fit)
    assert made.mask is mask and made.nocs_map is nocs
    assert made.crop.offset == crop.offset
    np.testing.assert_array_equal(made.crop.nocs, crop.nocs)


def test_the_network_outputs_on_windows_equal_the_full_image_paste():
    torch.manual_seed(0)
    model = build_model("cpu", min_size=48, max_size=64, box_score_thresh=0.0).eval()
    rgb = np.random.default_rng(1).integers(0, 255, (96, 128, 3), dtype=np.uint8)  # resized by 1/2 inside
    with torch.no_grad():
        (full,) = to_image_predictions(model([image_tensor(rgb)]))
    (windowed,) = predict(model, [rgb])
    assert len(windowed) == len(full) > 0
    np.testing.assert_array_equal(windowed.boxes_xyxy, full.boxes_xyxy)
    np.testing.assert_array_equal(windowed.scores, full.scores)
    np.testing.assert_array_equal(windowed.class_ids, full.class_ids)
    assert windowed.masks.any()
    np.testing.assert_array_equal(windowed.masks, full.masks)
    np.testing.assert_array_equal(windowed.nocs, full.nocs)
    for crop, mask in zip(windowed.crops, full.masks):
        assert crop.mask.size < mask.size  # box-sized, not the image
        outside = mask.copy()
        outside[crop.window] = False
        assert not outside.any()  # nothing of the mask lies outside its window


def test_min_score_inside_the_network_keeps_exactly_the_detections_above_it():
    torch.manual_seed(0)
    model = build_model("cpu", min_size=48, max_size=64, box_score_thresh=0.0).eval()
    rgb = np.random.default_rng(2).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    (everything,) = predict(model, [rgb])
    assert len(everything) > 4
    threshold = float(everything.scores[len(everything) // 2])  # a score that is there: >= keeps it
    (above,) = predict(model, [rgb], min_score=threshold)
    keep = everything.scores >= threshold
    assert 0 < len(above) == keep.sum() < len(everything)
    np.testing.assert_array_equal(above.boxes_xyxy, everything.boxes_xyxy[keep])
    np.testing.assert_array_equal(above.scores, everything.scores[keep])
    np.testing.assert_array_equal(above.masks, everything.masks[keep])
    np.testing.assert_array_equal(above.nocs, everything.nocs[keep])
    assert model.roi_heads.score_thresh == 0.0  # the model's own threshold is back


def test_max_detections_keeps_the_best_ones_with_their_fits():
    torch.manual_seed(0)
    model = build_model("cpu", min_size=48, max_size=64, box_score_thresh=0.0).eval()
    rgb = np.random.default_rng(2).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    depth = np.full((48, 64), 0.8, np.float32)
    everything = Predictor(model, device="cpu").predict(rgb, depth, K_SMALL)
    assert len(everything) > 3
    heads_ran_on = []
    hook = model.roi_heads.nocs_head.register_forward_hook(lambda m, inputs, out: heads_ran_on.append(len(out)))
    capped = Predictor(model, device="cpu", max_detections=3).predict(rgb, depth, K_SMALL)
    hook.remove()
    assert heads_ran_on == [3]  # cut inside the network, before the NOCS head
    assert model.roi_heads.detections_per_img == 20  # the shared model's own cap is back
    assert len(capped) == 3
    for a, b in zip(capped, everything[:3]):
        assert a.class_id == b.class_id and a.score == b.score
        np.testing.assert_array_equal(a.mask, b.mask)
        assert (a.pose is None) == (b.pose is None)
        if a.pose is not None:
            np.testing.assert_array_equal(a.pose.rt, b.pose.rt)
    with pytest.raises(ValueError, match="max_detections"):
        Predictor(model, device="cpu", max_detections=0)
