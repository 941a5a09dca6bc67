"""The viewer's model source: background inference cached per frame, its 3D layers, table, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nocs_studio.frames import Frame
from nocs_studio.geometry import (
    Intrinsics,
    make_transform,
    rotation_about_y,
    transform_points,
)
from nocs_studio.overlays import nocs_to_rgb
from viewer.app import App
from viewer.box_scene import write_box_scene
from viewer.model_predictions import ModelPredictions, find_checkpoints
from viewer.object_clouds import INLIER_COLOR, OUTLIER_COLOR, object_cloud
from viewer.predictions import PredictedObject
from nocs_studio.io.sources import open_source


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """Two random-weight checkpoints (accuracy is not the point: the plumbing is) and a broken one."""
    from nocs_studio.model import build_model, save_checkpoint

    folder = tmp_path_factory.mktemp("ckpt")
    for seed, name in ((0, "tiny.pt"), (1, "other.pt")):
        torch.manual_seed(seed)
        save_checkpoint(folder / name, build_model("cpu", min_size=120, max_size=160, box_score_thresh=0.0,
                                                    box_detections_per_img=6))
    (folder / "broken.pt").write_bytes(b"not a checkpoint")
    (folder / "notes.txt").write_text("not offered")
    return folder


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return write_box_scene(tmp_path_factory.mktemp("model-scene"), frames=3)


class _CountingLoad:
    """``Predictor.load`` that counts the frames the network sees."""

    def __init__(self):
        self.calls: list[int] = []

    def __call__(self, path, *, device, max_detections):
        from nocs_studio.pipeline import Predictor

        predictor = Predictor.load(path, device=device, max_detections=max_detections)
        original = predictor.predict

        def predict(rgb, depth, k):
            self.calls.append(int(rgb.sum()))
            return original(rgb, depth, k)

        predictor.predict = predict
        return predictor


def _app(scene, model):
    app = App(open_source(scene.root, gts_dir=scene.gts_dir), model, port=0, point_budget=4000, prefetch=0)
    app.controls.score.value = 0.0  # random weights score low: show every detection
    return app


def test_model_detections_fill_the_scene_table_and_layers(scene, checkpoints):
    from nocs_studio.pipeline import Predictor

    load = _CountingLoad()
    model = ModelPredictions(checkpoints / "tiny.pt", device="cpu", max_detections=4, load=load)
    app = _app(scene, model)
    try:
        assert model.wait_idle(60)
        objects = app.current.predictions.objects
        assert not app.current.predictions.pending and 0 < len(objects) <= 4
        assert "detections:" in app.controls.status.content
        # The same detections as the pipeline run directly on the frame (same seed, same fits).
        frame = app.current.frame
        direct = [d for d in Predictor.load(checkpoints / "tiny.pt", device="cpu").predict(
            frame.rgb, frame.depth_m, frame.intrinsics)[:4] if d.pose is not None]
        assert [o.class_id for o in objects] == [d.class_id for d in direct]
        np.testing.assert_allclose(objects[0].rt, direct[0].pose.rt, atol=1e-9)
        np.testing.assert_array_equal(objects[0].mask, direct[0].mask)
        assert objects[0].inlier_ratio == pytest.approx(direct[0].fit.inlier_ratio)
        # The table has a row per detection with the inlier ratio.
        assert len(app.table._rows) == len(objects)
        assert f"<td style='padding:0 4px'>{100 * objects[0].inlier_ratio:.0f}</td>" in app.table.table.content
        # NOCS shape layer on by default: the top detection's NOCS map under its pose.
        assert "/scene/camera/det_0_shape" in app.scene.cloud_names()
        top = objects[0]
        rows, cols = np.nonzero(top.mask)
        expected = transform_points(top.rt, top.nocs[rows, cols].astype(np.float64) - 0.5)
        np.testing.assert_allclose(np.array(app.scene._shapes[0].points, np.float32), expected, atol=2e-3)
        # Fit inliers (off at start): green inliers and red outliers in the measured numbers.
        app.controls.layers["fit inliers"].value = True
        assert "/scene/camera/det_0_fit" in app.scene.cloud_names()
        colors = np.array(app.scene._fits[0].colors)
        inliers = (colors == INLIER_COLOR).all(axis=1).sum()
        assert inliers == len(direct[0].fit.inlier_pixels)
        assert inliers + (colors == OUTLIER_COLOR).all(axis=1).sum() == direct[0].fit.num_points
        # Observed points coloured by the predicted NOCS (the top detection is painted last).
        app.controls.layers["NOCS colours"].value = True
        pr, pc = app.current.cloud_pixels
        inside = np.flatnonzero(top.mask[pr, pc])
        assert len(inside)
        np.testing.assert_array_equal(app.scene._points.colors[inside[-1]],
                                      nocs_to_rgb(top.nocs[pr[inside[-1]], pc[inside[-1]]].astype(np.float32)))
        # The model ran ahead over the whole sequence, once a frame: going away and back runs nothing again.
        assert len(load.calls) == len(app.source) == 3
        app.show_frame(1)
        assert model.wait_idle(60) and len(app.current.predictions.objects) > 0
        app.show_frame(0)
        app.show_frame(1)
        assert model.wait_idle(60) and len(load.calls) == 3
        assert app.model_progress.text.content.startswith("**3/3** frames ready")
        assert not app.model_progress.bar.visible  # nothing left to do
        # The mAP counts the model's frames (the map panel evaluates GT against them).
        assert app.map_panel.wait() and app.map_panel.report.num_images == 2
    finally:
        app.stop()


def test_a_checkpoint_that_does_not_load_is_a_message_and_another_can_be_chosen(scene, checkpoints):
    model = ModelPredictions(checkpoints / "broken.pt", device="cpu")
    app = _app(scene, model)
    try:
        assert model.wait_idle(30)
        assert model.error is not None and "broken.pt" in model.error
        app.show_frame(1)
        assert "checkpoint does not load" in app.controls.status.content and "broken.pt" in app.controls.status.content
        assert "**checkpoint does not load**" in app.model_panel.status.content
        assert app.current.error is None and app.scene._points.visible  # the frames still play
        # The dropdown offers the checkpoints in the folder (not other files); choose a good one.
        assert set(app.model_panel.checkpoint.options) == {"broken.pt", "other.pt", "tiny.pt"}
        app.model_panel.checkpoint.value = "other.pt"
        assert model.wait_idle(60) and model.error is None
        assert app.current.index == 1 and len(app.current.predictions.objects) > 0
        assert "other.pt" in app.title.content and "frames done" in app.model_panel.status.content
    finally:
        app.stop()


def test_find_checkpoints_next_to_it_and_in_a_models_folder(tmp_path):
    (tmp_path / "models").mkdir()
    for name in ("a.pt", "b.pth", "models/c.ckpt", "readme.md"):
        (tmp_path / name).write_bytes(b"x")
    assert [p.name for p in find_checkpoints(tmp_path / "a.pt")] == ["a.pt", "b.pth", "c.ckpt"]


def test_object_cloud_known_inliers_and_shape():
    k = Intrinsics(10.0, 10.0, 1.5, 1.5, 4, 4)
    depth = np.full((4, 4), 2.0, np.float32)
    depth[0, 0] = 0.0  # no measurement: no observed point, but still a shape point
    mask = np.zeros((4, 4), bool)
    mask[0:2, 0:2] = True
    nocs = np.zeros((4, 4, 3), np.float32)
    nocs[mask] = [[0.5, 0.5, 0.5], [1.0, 0.5, 0.5], [0.5, 1.0, 0.5], [0.5, 0.5, 1.0]]
    rt = make_transform(rotation_about_y(np.pi / 2), [0.0, 0.0, 2.0], 0.2)
    obj = PredictedObject(1, 0.9, rt, np.ones(3) / np.sqrt(3), mask=mask, nocs=nocs,
                          inlier_ratio=2 / 3, inlier_pixels=np.array([[0, 1], [1, 1]]))
    cloud = object_cloud(Frame(np.zeros((4, 4, 3), np.uint8), depth, k, "f"), obj)
    np.testing.assert_allclose(cloud.observed, [[-0.1, -0.3, 2.0], [-0.3, -0.1, 2.0], [-0.1, -0.1, 2.0]],
                               atol=1e-6)
    assert cloud.inlier.tolist() == [True, False, True]
    assert [tuple(c) for c in cloud.fit_colors] == [INLIER_COLOR, OUTLIER_COLOR, INLIER_COLOR]
    # NOCS centre -> the translation; +x half a unit -> 0.1 m along R's first column (-z here).
    np.testing.assert_allclose(cloud.shape[:2], [[0, 0, 2.0], [0, 0, 1.9]], atol=1e-6)
    assert tuple(cloud.shape_colors[1]) == (255, 128, 128)


def test_view_with_a_missing_checkpoint_exits_2(scene, tmp_path, capsys):
    from nocs_studio.cli import main

    assert main(["view", str(scene.root), "--model", str(tmp_path / "nope.pt")]) == 2
    assert "nope.pt" in capsys.readouterr().err


def test_run_viewer_with_a_broken_checkpoint_says_so_and_keeps_serving(scene, checkpoints, capsys):
    import threading
    import urllib.request

    from viewer.serve import run_viewer

    stop = threading.Event()
    thread = threading.Thread(target=run_viewer, args=(scene.root,), daemon=True, kwargs={
        "model": checkpoints / "broken.pt", "gts_dir": scene.gts_dir, "port": 0, "stop_event": stop})
    thread.start()
    out = err = ""
    for _ in range(400):
        captured = capsys.readouterr()
        out, err = out + captured.out, err + captured.err
        if "viewer at " in out and "does not load" in err:
            break
        thread.join(0.05)
    try:
        assert "error: checkpoint does not load" in err and "broken.pt" in err
        url = out.split("viewer at ", 1)[1].split()[0]
        assert b"<html" in urllib.request.urlopen(url, timeout=10).read().lower()  # still serving
    finally:
        stop.set()
        thread.join(10)
    assert not thread.is_alive()


class _GatedLoad:
    """A stand-in network that finds nothing and computes a frame only when the test lets it."""

    def __init__(self):
        import threading

        self.gate = threading.Semaphore(0)
        self.frames: list[int] = []

    def __call__(self, path, *, device, max_detections):
        gated = self

        class _Predictor:
            def predict(self, rgb, depth, k):
                assert gated.gate.acquire(timeout=120), "the test never let this frame run"
                gated.frames.append(int(rgb.sum()))
                return []

        return _Predictor()


def _wait(predicate, timeout_s=60.0):
    """True once ``predicate()`` is (the worker and playback threads catch up); False after ``timeout_s``."""
    import time

    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def test_the_model_runs_ahead_and_play_waits_for_its_frames(scene, checkpoints):
    gated = _GatedLoad()
    model = ModelPredictions(checkpoints / "tiny.pt", device="cpu", load=gated)
    app = _app(scene, model)
    try:
        assert app.model_progress is not None and app.controls.wait_for_model.value  # on when a model runs
        assert _wait(lambda: model.state().running == 0)  # the frame on screen first
        assert "**0/3** frames ready" in app.model_progress.text.content and app.model_progress.bar.visible
        assert "not reached this frame" in app.controls.status.content
        gated.gate.release()  # frame 1 of 3 done
        assert _wait(lambda: model.is_ready(0) and model.state().running == 1)
        assert _wait(lambda: "**1/3** frames ready" in app.model_progress.text.content)
        assert app.model_progress.bar.value == pytest.approx(100 / 3)
        # Playing fast, it stops short of the frame the model has not done and says so.
        app.controls.fps.value = 30.0
        app.controls.set_playing(True)
        assert _wait(lambda: app.controls.waiting_for == 1)
        assert app.current.index == 0 and app.frames_shown == 1
        assert "Play waits for frame 2" in app.model_progress.text.content
        gated.gate.release()  # frame 2 done: playback moves on to it, then waits for frame 3
        assert _wait(lambda: app.controls.waiting_for == 2)
        assert app.current.index == 1 and not app.current.predictions.pending
        app.controls.set_playing(False)
        assert app.controls.waiting_for is None and "waits" not in app.model_progress.text.content
        # Without waiting, playback runs over the pending frame.
        app.controls.wait_for_model.value = False
        shown = app.frames_shown
        app.controls.set_playing(True)
        assert _wait(lambda: app.frames_shown >= shown + 4)
        app.controls.set_playing(False)
        gated.gate.release()
        assert model.wait_idle(60) and len(gated.frames) == 3  # each frame ran once
        assert "**3/3** frames ready" in app.model_progress.text.content and not app.model_progress.bar.visible
    finally:
        for _ in range(3):
            gated.gate.release()
        app.stop()


def test_playback_does_not_wait_for_a_checkpoint_that_does_not_load(scene, checkpoints):
    model = ModelPredictions(checkpoints / "broken.pt", device="cpu")
    app = _app(scene, model)
    try:
        assert model.wait_idle(30) and model.error is not None
        assert all(model.is_ready(i) for i in range(3))
        app.controls.fps.value = 30.0
        app.controls.set_playing(True)
        assert _wait(lambda: app.frames_shown >= 4)
        app.controls.set_playing(False)
        assert "does not run" in app.model_progress.text.content
    finally:
        app.stop()
