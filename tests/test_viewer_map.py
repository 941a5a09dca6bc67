"""The viewer's mAP over the frames seen: the evaluator's numbers on the seen frames, and the curves."""

from __future__ import annotations

import numpy as np
import pytest

from nocs_studio.evaluate import evaluate
from nocs_studio.io.results import load_result
from viewer.app import App
from viewer.box_scene import write_box_scene
from viewer.predictions import ResultsPredictions
from nocs_studio.io.sources import open_source


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return write_box_scene(tmp_path_factory.mktemp("map"), frames=4, corrupt_frame=2)


@pytest.fixture()
def app(scene):
    source = open_source(scene.root, gts_dir=scene.gts_dir)
    app = App(source, ResultsPredictions(scene.results_dir, source.frame_ids), port=0, cache_frames=4,
              point_budget=2000, prefetch=0)
    yield app
    app.stop()


def test_map_of_frames_seen_has_the_known_answers_and_matches_eval(app, scene):
    for index in (1, 2, 3):  # frame 2 is unreadable: seen, but not an image of the evaluation
        app.show_frame(index)
    assert app.map_panel.wait()
    report = app.map_panel.report
    assert report.num_images == 3 and report.protocol == "exact"
    mean = report.metrics()["mean"]
    # Every prediction is its GT turned 6 degrees and shifted 2 cm: nothing within 5 degrees,
    # everything within 10 degrees and 5 cm, and the boxes overlap well.
    assert mean["5deg5cm"] == 0.0 and mean["5deg2cm"] == 0.0
    assert mean["10deg5cm"] == pytest.approx(100.0) and mean["10deg10cm"] == pytest.approx(100.0)
    assert mean["3D25"] == pytest.approx(100.0)
    # The same numbers as ``nocs-studio eval`` on those frames' results pickles.
    files = [scene.results_dir / f"results_test_scene_1_{i:04d}.pkl" for i in (0, 1, 3)]
    expected = evaluate([load_result(f) for f in files], protocol="exact")
    np.testing.assert_allclose(report.iou_ap, expected.iou_ap)
    np.testing.assert_allclose(report.pose_ap, expected.pose_ap)
    text = app.map_panel.metrics.content
    assert "**3** images of 4 frames seen" in text and "10deg5cm" in text and "100.0" in text
    figure = app.map_panel.plot.figure
    assert app.map_panel.plot.visible
    names = [trace.name for trace in figure.data]
    assert names == ["bottle", "laptop", "mug", "mean"] * 3  # 3 panels, classes in id order
    iou_mean = next(t for t in figure.data if t.name == "mean")
    np.testing.assert_allclose(np.array(iou_mean.y), expected.mean_iou_ap)


def test_protocol_choice_and_reset_reevaluate(app):
    app.show_frame(1)
    assert app.map_panel.wait()
    app.controls.protocol.value = "nocs2019"
    assert app.map_panel.wait()
    assert app.map_panel.report.protocol == "nocs2019" and "`nocs2019`" in app.map_panel.metrics.content
    app.map_panel.clear()
    assert app.map_panel.wait()
    assert app.map_panel.report is None and not app.map_panel.plot.visible
    assert "No frame" in app.map_panel.metrics.content


def test_frames_without_predictions_are_not_evaluated(scene):
    source = open_source(scene.root, gts_dir=scene.gts_dir)
    app = App(source, port=0, point_budget=2000, prefetch=0)
    try:
        app.show_frame(1)
        assert app.map_panel.wait()
        assert app.map_panel.report is None and app.map_panel.evaluations == 0
    finally:
        app.stop()
