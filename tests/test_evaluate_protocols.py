"""``evaluate`` end to end: known APs, absent classes, the 2019 loop oracle, table, JSON and plots."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from benchmarks.nocs2019_loop import evaluate_loop
from benchmarks.synthetic_results import synthetic_results
from nocs_studio.categories import BOTTLE, CAMERA, CLASS_NAMES, LAPTOP, MUG, OBJECT_CLASS_IDS
from nocs_studio.errors import DataError
from nocs_studio.evaluate import IOU_THRESHOLDS, METRIC_KEYS, PROTOCOLS, EvalReport, evaluate
from nocs_studio.geometry import make_transform, random_rotation, rotation_about_y
from nocs_studio.io.results import ImageResult

CORNER_PROTOCOLS = ("fixed", "nocs2019")


def _has_exact_iou() -> bool:
    try:
        import nocs_studio.geometry.box_iou  # noqa: F401
    except ImportError:
        return False
    return True


def _protocols_available() -> list[str]:
    return list(PROTOCOLS) if _has_exact_iou() else list(CORNER_PROTOCOLS)


def _result(gt=(), pred=(), image_id=0) -> ImageResult:
    """gt: (class, rt, scales[, handle_visible]) tuples; pred: (class, rt, scales, score) tuples."""
    gt = [g if len(g) == 4 else (*g, 1) for g in gt]
    return ImageResult(
        source="",
        image_id=image_id,
        image_path=f"test/{image_id:04d}",
        gt_class_ids=np.array([g[0] for g in gt], dtype=np.int64),
        gt_rts=np.array([g[1] for g in gt], dtype=np.float64).reshape(-1, 4, 4),
        gt_scales=np.array([g[2] for g in gt], dtype=np.float64).reshape(-1, 3),
        gt_handle_visibility=np.array([g[3] for g in gt], dtype=np.int64),
        gt_bboxes=np.zeros((len(gt), 4), dtype=np.int64),
        pred_class_ids=np.array([p[0] for p in pred], dtype=np.int64),
        pred_bboxes=np.ones((len(pred), 4), dtype=np.int64),
        pred_scores=np.array([p[3] for p in pred], dtype=np.float32),
        pred_rts=np.array([p[1] for p in pred], dtype=np.float64).reshape(-1, 4, 4),
        pred_scales=np.array([p[2] for p in pred], dtype=np.float64).reshape(-1, 3),
    )


def _object(rng, x: float, z: float = 1.0):
    extents = rng.uniform(0.4, 1.0, 3)
    return make_transform(random_rotation(rng), [x, 0.0, z], 0.2), extents / np.linalg.norm(extents)


def _metric(report: EvalReport, name: str, key: str) -> float | None:
    return report.metrics()[name][key]


@pytest.mark.parametrize("protocol", _protocols_available())
def test_perfect_predictions_score_100_everywhere(protocol):
    rng = np.random.default_rng(0)
    images = []
    for image_id in range(2):
        gt, pred = [], []
        for k, class_id in enumerate(OBJECT_CLASS_IDS):
            rt, scales = _object(rng, x=0.6 * k - 1.5, z=2.0 + image_id)
            gt.append((class_id, rt, scales, image_id))   # mugs: handle hidden in image 0, visible in 1
            pred.append((class_id, rt, scales, 0.5 + 0.05 * k))
        images.append(_result(gt, pred, image_id))
    report = evaluate(images, protocol=protocol)
    for name in [*CLASS_NAMES[1:], "mean"]:
        for key in METRIC_KEYS:
            assert _metric(report, name, key) == pytest.approx(100.0), (name, key)
    assert report.num_gt.tolist() == [2] * 6 and report.num_gt_pose.tolist() == [2] * 6
    # IoU 1 is never strictly above the last threshold 1.0.
    assert np.all(report.iou_ap[:, -1] == 0) and np.all(report.iou_ap[:, :-1] == 100)


def test_one_miss_halves_3d_ap_but_not_pose_ap():
    rng = np.random.default_rng(1)
    (rt_a, s_a), (rt_b, s_b) = _object(rng, -0.3), _object(rng, 0.3)
    image = _result(gt=[(CAMERA, rt_a, s_a), (CAMERA, rt_b, s_b)], pred=[(CAMERA, rt_a, s_a, 0.9)])
    report = evaluate([image], protocol="fixed")
    # IoU: recall 1/2 at precision 1 -> 50. Pose AP only counts the GT matched at IoU 0.1 (one):
    # recall 1 at precision 1 -> 100. This is the published protocol's behaviour.
    assert _metric(report, "camera", "3D50") == pytest.approx(50.0)
    assert _metric(report, "camera", "5deg2cm") == pytest.approx(100.0)
    assert report.num_gt[2] == 2 and report.num_gt_pose[2] == 1


@pytest.mark.parametrize("fp_score, expected_3d", [(0.95, 25.0), (0.5, 50.0)])
def test_false_positive_above_or_below_the_true_positive(fp_score, expected_3d):
    rng = np.random.default_rng(2)
    (rt_a, s_a), (rt_b, s_b) = _object(rng, -0.3), _object(rng, 0.3)
    far_rt, far_s = _object(rng, 3.0, z=4.0)   # overlaps nothing
    image = _result(
        gt=[(LAPTOP, rt_a, s_a), (LAPTOP, rt_b, s_b)],
        pred=[(LAPTOP, rt_a, s_a, 0.9), (LAPTOP, far_rt, far_s, fp_score)],
    )
    report = evaluate([image], protocol="nocs2019")
    # FP first: precision 0 then 1/2 at recall 1/2 -> 0.5 * 0.5. FP last: recall 1/2 at precision 1.
    assert _metric(report, "laptop", "3D25") == pytest.approx(expected_3d)
    assert _metric(report, "laptop", "10deg10cm") == pytest.approx(100.0)   # the FP is not kept for pose


def test_pose_ap_counts_rotation_error_against_thresholds():
    rng = np.random.default_rng(4)
    rt, scales = _object(rng, 0.0)
    yawed = rt @ make_transform(rotation_about_y(np.radians(7.0)), np.zeros(3))
    gt = [(MUG, rt, scales, 1), (BOTTLE, _moved(rt, 0.5), scales)]
    pred = [(MUG, yawed, scales, 0.8), (BOTTLE, _moved(yawed, 0.5), scales, 0.7)]
    report = evaluate([_result(gt, pred)], protocol="fixed")
    # A visible-handle mug yawed 7 degrees fails 5 deg and passes 10 deg; a bottle does not care.
    assert _metric(report, "mug", "5deg5cm") == pytest.approx(0.0)
    assert _metric(report, "mug", "10deg5cm") == pytest.approx(100.0)
    assert _metric(report, "bottle", "5deg2cm") == pytest.approx(100.0)


def _moved(rt: np.ndarray, dx: float) -> np.ndarray:
    moved = rt.copy()
    moved[0, 3] += dx
    return moved


def test_absent_class_is_reported_absent_and_left_out_of_the_mean():
    rng = np.random.default_rng(5)
    (rt_a, s_a), (rt_b, s_b) = _object(rng, -0.3), _object(rng, 0.3)
    fp_rt, fp_s = _object(rng, 3.0, z=4.0)
    image = _result(
        gt=[(CAMERA, rt_a, s_a), (LAPTOP, rt_b, s_b)],
        pred=[(CAMERA, rt_a, s_a, 0.9), (BOTTLE, fp_rt, fp_s, 0.8)],   # a bottle FP, no bottle GT
    )
    report = evaluate([image, _result(image_id=1)], protocol="nocs2019")
    data = report.to_dict()
    json.dumps(data, allow_nan=False)   # no NaN anywhere
    assert data["num_images"] == 1
    assert data["per_class"]["bottle"]["absent"] is True and data["per_class"]["bottle"]["3D50"] is None
    assert data["per_class"]["bottle"]["num_pred"] == 1
    assert data["per_class"]["laptop"]["absent"] is False and data["per_class"]["laptop"]["3D50"] == 0.0
    assert data["mean_over"] == ["camera", "laptop"]
    assert data["mean"]["3D50"] == pytest.approx(50.0)   # (100 + 0) / 2, not over six classes
    assert np.all(np.isnan(report.iou_ap[0])) and not report.present[0]
    table = report.format_table()
    bottle_row = next(line for line in table.splitlines() if line.startswith("bottle"))
    assert bottle_row.split()[3:] == ["-"] * len(METRIC_KEYS) and "nan" not in table.lower()
    mean_row = next(line for line in table.splitlines() if line.startswith("mean"))
    assert mean_row.split()[3:6] == ["50.0"] * 3   # 3D25, 3D50, 3D75: camera 100, laptop 0


def test_no_results_at_all_gives_absent_everything():
    report = evaluate([], protocol="fixed")
    data = report.to_dict()
    assert data["mean"] == {key: None for key in METRIC_KEYS} and data["mean_over"] == []
    assert "-" in report.format_table()


def test_unknown_protocol_is_refused():
    with pytest.raises(ValueError, match="protocol"):
        evaluate([], protocol="voc")


def _exact_threshold_image(image_id: int) -> ImageResult:
    """Dyadic axis-aligned boxes whose IoUs land exactly on grid thresholds (24/100, 25/100, 1, 0)."""
    def pose(z):
        return make_transform(np.eye(3), [0.0, 0.0, z])

    return _result(
        gt=[
            (CAMERA, pose(2.25), [0.5, 2.0, 1.0]),
            (LAPTOP, pose(2.25), [1.0, 1.0, 0.5]),
            (MUG, pose(3.0), [0.5, 0.5, 0.5], 1),
        ],
        pred=[
            (CAMERA, pose(2.0), [0.5, 1.0, 0.5], 0.7),   # fixed IoU 0.25, nocs2019 IoU 0.24 exactly
            (LAPTOP, pose(2.0), [0.5, 0.5, 0.5], 0.7),   # nocs2019 IoU 0.2: above 0.2 once in float32
            (MUG, pose(3.0), [0.5, 0.5, 0.5], 0.7),      # identical: IoU 1
            (MUG, pose(9.0), [0.5, 0.5, 0.5], 0.7),      # disjoint: IoU 0, tied score
        ],
        image_id=image_id,
    )


@pytest.mark.parametrize("protocol", CORNER_PROTOCOLS)
def test_vectorised_protocol_equals_the_loop_reference(protocol):
    datasets = [
        synthetic_results(6, seed=11),
        synthetic_results(6, seed=12, score_step=0.25, empty_images=2),   # ties in scores, empty images
        synthetic_results(5, seed=13, max_objects=2, max_false_positives=3, rotation_noise_deg=20,
                          translation_noise_cm=6),
        [_exact_threshold_image(0), _result(image_id=1), _exact_threshold_image(2)],
    ]
    for results in datasets:
        report = evaluate(results, protocol=protocol)
        reference = evaluate_loop(results, protocol=protocol)
        assert report.num_gt.tolist() == reference["num_gt"].tolist()
        assert report.num_gt_pose.tolist() == reference["num_gt_pose"].tolist()
        np.testing.assert_array_equal(np.isnan(report.iou_ap), np.isnan(reference["iou_ap"]))
        np.testing.assert_allclose(report.iou_ap / 100, reference["iou_ap"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(report.pose_ap / 100, reference["pose_ap"], rtol=0, atol=1e-9)
    absent_somewhere = any(not evaluate(r, protocol=protocol).present.all() for r in datasets)
    assert absent_somewhere


def test_the_exact_threshold_image_really_sits_on_thresholds():
    report = {p: evaluate([_exact_threshold_image(0)], protocol=p) for p in CORNER_PROTOCOLS}
    i24, i25, i20 = (int(np.flatnonzero(np.isclose(IOU_THRESHOLDS, v))[0]) for v in (0.24, 0.25, 0.20))
    camera, laptop = 2, 4
    # fixed: the camera IoU is exactly 0.25, so it matches at 0.24 but not at 0.25 (strictly above).
    assert report["fixed"].iou_ap[camera, i24] == 100 and report["fixed"].iou_ap[camera, i25] == 0
    # nocs2019: the quirk IoU is exactly 0.24 and float32(0.24) < 0.24: no match at 0.24 ...
    assert report["nocs2019"].iou_ap[camera, i24 - 1] == 100 and report["nocs2019"].iou_ap[camera, i24] == 0
    # ... while float32(0.2) > 0.2 matches at 0.2, which a float64 IoU would not.
    assert report["nocs2019"].iou_ap[laptop, i20] == 100 and report["nocs2019"].iou_ap[laptop, i20 + 1] == 0
    assert float(np.float32(0.2)) > 0.2 and float(np.float32(0.24)) < 0.24


@pytest.mark.skipif(not _has_exact_iou(), reason="geometry.box_iou not available yet")
def test_exact_protocol_equals_the_loop_reference_with_the_oriented_iou():
    from nocs_studio.geometry.box_iou import oriented_box_iou

    def pair_iou(rt_1, rt_2, scales_1, scales_2):
        return float(oriented_box_iou(rt_1, scales_1, rt_2, scales_2))

    results = synthetic_results(4, seed=21, max_objects=4)
    report = evaluate(results, protocol="exact")
    reference = evaluate_loop(results, pair_iou=pair_iou)
    np.testing.assert_allclose(report.iou_ap / 100, reference["iou_ap"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(report.pose_ap / 100, reference["pose_ap"], rtol=0, atol=1e-9)


def test_protocols_differ_only_through_iou():
    results = synthetic_results(8, seed=31)
    reports = {p: evaluate(results, protocol=p) for p in _protocols_available()}
    # Pose errors are the same; the quirk IoU inflates overlaps of boxes near each other.
    assert not np.allclose(reports["fixed"].iou_ap, reports["nocs2019"].iou_ap, equal_nan=True)
    for report in reports.values():
        assert report.protocol in PROTOCOLS
        assert np.all((report.iou_ap[report.present] >= 0) & (report.iou_ap[report.present] <= 100))


def test_table_lists_classes_then_mean_with_the_same_numbers_as_the_dict():
    report = evaluate(synthetic_results(8, seed=41), protocol="fixed")
    data = report.to_dict()
    lines = report.format_table().splitlines()
    rows = [line.split() for line in lines[2:]]
    assert [r[0] for r in rows[:7]] == [*CLASS_NAMES[1:], "mean"]
    for row in rows[:7]:
        values = data["mean"] if row[0] == "mean" else data["per_class"][row[0]]
        for key, cell in zip(METRIC_KEYS, row[3:]):
            assert cell == ("-" if values[key] is None else f"{values[key]:.1f}")


def test_write_plots_writes_the_three_curves_and_the_figure(tmp_path):
    report = evaluate(synthetic_results(6, seed=51), protocol="fixed")
    paths = report.write_plots(tmp_path / "plots")
    assert sorted(p.name for p in paths) == ["ap_3d_iou.png", "ap_curves.png", "ap_rotation.png", "ap_translation.png"]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(DataError, match="not a folder"):
        report.write_plots(blocker)


def test_curves_have_the_documented_shapes_and_grids():
    report = evaluate(synthetic_results(3, seed=61), protocol="nocs2019")
    assert report.iou_ap.shape == (6, 101) and report.pose_ap.shape == (6, 62, 32)
    assert report.degree_thresholds[-1] == 360 and report.shift_thresholds_cm[-1] == 100
    assert report.shift_thresholds_cm[10] == 5.0 and report.degree_thresholds[10] == 10
    assert math.isclose(report.iou_thresholds[50], 0.5)
    with pytest.raises(ValueError):
        report.iou_ap[0, 0] = 1.0   # read-only
