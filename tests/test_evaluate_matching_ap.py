"""Greedy matching over threshold grids and VOC AP against hand-worked examples."""

from __future__ import annotations

import numpy as np
import pytest

from nocs_studio.evaluate import average_precision, match_by_iou, match_by_pose


def test_iou_match_needs_strictly_more_than_the_threshold():
    thresholds = np.array([0.3, 0.5, 0.6])
    pred, gt = match_by_iou(np.array([[0.5, 0.3]]), thresholds)
    # 0.3: GT 0 (0.5 > 0.3). 0.5: 0.5 is equal (no match, no stop), then 0.3 < 0.5 stops. 0.6: stop.
    assert pred[:, 0].tolist() == [0, -1, -1]
    assert gt.tolist() == [[0, -1], [-1, -1], [-1, -1]]


def test_iou_match_skips_taken_ground_truth_and_stops_below_threshold():
    iou = np.array([[0.6, 0.2], [0.6, 0.45]])
    pred, gt = match_by_iou(iou, np.array([0.1, 0.4, 0.5]))
    # Prediction 0 (higher score) takes GT 0 everywhere; prediction 1 gets GT 1 only where 0.45 > t.
    assert pred.tolist() == [[0, 1], [0, 1], [0, -1]]
    assert gt.tolist() == [[0, 1], [0, 1], [0, -1]]


def test_iou_match_with_tied_ious_follows_reversed_argsort():
    iou = np.array([[0.7, 0.7, 0.7]])
    expected = int(np.argsort(iou[0])[::-1][0])
    pred, _ = match_by_iou(iou, np.array([0.5]))
    assert pred[0, 0] == expected


def test_iou_match_empty_sides():
    pred, gt = match_by_iou(np.zeros((0, 2)), np.array([0.1, 0.2]))
    assert pred.shape == (2, 0) and gt.tolist() == [[-1, -1], [-1, -1]]
    pred, gt = match_by_iou(np.zeros((3, 0)), np.array([0.1]))
    assert pred.tolist() == [[-1, -1, -1]] and gt.shape == (1, 0)


def test_pose_match_takes_the_first_candidate_within_both_limits():
    # GT order by degrees + cm: GT 1 (3 + 4 = 7), then GT 0 (8 + 1 = 9).
    degrees = np.array([[8.0, 3.0]])
    shifts = np.array([[1.0, 4.0]])
    pred, gt = match_by_pose(degrees, shifts, np.array([5.0, 10.0]), np.array([2.0, 5.0]))
    # (5, 2): neither; (5, 5): GT 1; (10, 2): GT 1 fails on cm, the walk goes on to GT 0; (10, 5): GT 1.
    assert pred[:, :, 0].tolist() == [[-1, 1], [0, 1]]
    assert gt[1, 0].tolist() == [0, -1]


def test_pose_match_equal_to_threshold_matches_and_second_prediction_gets_the_rest():
    degrees = np.array([[5.0, 1.0], [0.5, 0.5]])
    shifts = np.array([[2.0, 1.0], [0.5, 0.5]])
    pred, gt = match_by_pose(degrees, shifts, np.array([5.0]), np.array([2.0]))
    assert pred[0, 0].tolist() == [1, 0]   # prediction 0 takes GT 1 (sum 2), prediction 1 GT 0
    pred, _ = match_by_pose(degrees[:1, :1], shifts[:1, :1], np.array([5.0]), np.array([2.0]))
    assert pred[0, 0].tolist() == [0]      # 5 <= 5 and 2 <= 2


def test_ap_of_tp_fp_tp_with_three_ground_truths():
    # precision 1, 1/2, 2/3 at recall 1/3, 1/3, 2/3; envelope 1, 2/3, 2/3: AP = 1/3 + 1/3 * 2/3 = 5/9.
    ap = average_precision(np.array([True, False, True]), np.array([0.9, 0.8, 0.7]), 3)
    assert ap == pytest.approx(5 / 9, abs=1e-7)


def test_ap_ranks_by_score_not_by_input_order():
    # The false positive outranks the true positive: precision 0 then 1/2 at recall 1/2 (2 GT).
    ap = average_precision(np.array([True, False]), np.array([0.4, 0.9]), 2)
    assert ap == pytest.approx(0.25)
    assert average_precision(np.array([True, False]), np.array([0.9, 0.4]), 2) == pytest.approx(0.5)


def test_ap_over_a_grid_of_thresholds_at_once():
    hits = np.array([[[True, True], [True, False]], [[False, True], [False, False]]])
    ap = average_precision(hits, np.array([0.8, 0.6]), 2)
    assert ap.shape == (2, 2)
    np.testing.assert_allclose(ap, [[1.0, 0.5], [0.25, 0.0]])


def test_ap_recall_is_float32_as_in_the_public_code():
    # 1/3 in float32 is 0.3333333432674408: the public AP of a single TP among 3 GT is that number.
    ap = average_precision(np.array([True]), np.array([0.5]), 3)
    assert ap == float(np.float32(1) / np.float32(3))
    assert ap != 1 / 3


def test_ap_without_detections_is_zero_and_without_ground_truth_is_refused():
    assert average_precision(np.zeros((4, 0), bool), np.zeros(0), 5).tolist() == [0.0] * 4
    with pytest.raises(ValueError):
        average_precision(np.array([True]), np.array([0.5]), 0)
