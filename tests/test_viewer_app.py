"""The viewer's Python side on a real viser server (no browser): frames, filters, selection, errors."""

from __future__ import annotations

import numpy as np
import pytest

from nocs_studio.categories import BOTTLE, CLASS_COLORS, LAPTOP
from nocs_studio.geometry import Intrinsics, make_transform, rotation_about_y
from nocs_studio.io.gt_pickles import FrameGroundTruth
from viewer.app import App
from viewer.box_scene import PRED_ROTATION_ERROR_DEG, write_box_scene
from viewer.frame_cache import downsample_cloud
from viewer.object_rows import object_rows
from viewer.predictions import PredictedObject, ResultsPredictions
from viewer.scene_panel import SELECTED_COLOR, line_color
from nocs_studio.io.sources import open_source


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return write_box_scene(tmp_path_factory.mktemp("scene"), frames=4, corrupt_frame=2)


@pytest.fixture()
def app(scene):
    source = open_source(scene.root, gts_dir=scene.gts_dir)
    app = App(source, ResultsPredictions(scene.results_dir, source.frame_ids), port=0, cache_frames=2,
              point_budget=5000, prefetch=0)
    yield app
    app.stop()


def _visible(app, prefix):
    return [name for name in app.scene.node_names() if name.startswith(prefix)]


def test_first_frame_shows_cloud_boxes_and_table(app, scene):
    assert app.server.get_host() == "127.0.0.1"
    assert _visible(app, "/scene/camera/det_") == [f"/scene/camera/det_{k}" for k in range(3)]
    assert _visible(app, "/scene/camera/gt_") == [f"/scene/camera/gt_{k}" for k in range(3)]
    points = app.scene._points.points
    assert 0 < len(points) <= 5000
    rows = app.current.rows
    # Predictions are the GT turned by 6 degrees and moved by 2 cm, with the same size.
    assert [r.rotation_error_deg for r in rows] == pytest.approx([PRED_ROTATION_ERROR_DEG] * 3, abs=1e-6)
    assert [r.translation_error_cm for r in rows] == pytest.approx([2.0] * 3, abs=1e-6)
    assert [r.size_error_pct for r in rows] == pytest.approx([0.0] * 3, abs=1e-6)
    assert "laptop" in app.table.table.content and "6.0" in app.table.table.content


def test_slider_changes_frame_and_scene(app, scene):
    before = np.array(app.scene._points.points)
    box_before = np.array(app.scene._boxes[0].points)
    app.controls.frame.value = 1
    assert app.current.index == 1 and "scene_1/0001" in app.controls.status.content
    assert not np.array_equal(before, app.scene._points.points)
    # The detection box follows the frame's pose.
    expected = scene.poses[1][0].translation
    centre = np.array(app.scene._boxes[0].points)[:12].reshape(-1, 3).mean(axis=0)
    assert not np.allclose(box_before, app.scene._boxes[0].points)
    assert np.linalg.norm(centre - expected) < 0.05  # GT centre + the 2 cm shift


def test_corrupt_frame_is_marked_and_the_rest_play(app):
    app.controls.frame.value = 2
    assert "unreadable" in app.controls.status.content and "0002_color.png" in app.controls.status.content
    assert not app.scene._points.visible and app.scene.node_names() == []
    app.controls.step_frames(1)
    assert app.current.index == 3 and app.current.error is None
    assert app.scene._points.visible and len(_visible(app, "/scene/camera/det_")) == 3


def test_score_threshold_class_filter_and_layers(app):
    app.controls.score.value = 0.6  # scores are 0.9, 0.7, 0.5
    assert len(_visible(app, "/scene/camera/det_")) == 2
    assert len(app.table._rows) == 2
    app.controls.score.value = 0.0
    app.controls.classes[LAPTOP].value = False
    assert len(_visible(app, "/scene/camera/det_")) == 2 and len(_visible(app, "/scene/camera/gt_")) == 2
    app.controls.layers["points"].value = False
    assert not app.scene._points.visible


def test_selecting_an_object_fills_details_and_highlights_it(app):
    app.select(1)
    assert app.options.selected == 1
    assert "mug 0.70" in app.table.detail.content and "6.0" in app.table.detail.content
    box = app.scene._boxes[1]
    assert box.thickness == 6 and tuple(np.array(box.colors)[0, 0]) == tuple(line_color(SELECTED_COLOR))
    assert tuple(np.array(app.scene._boxes[0].colors)[0, 0]) == tuple(line_color(CLASS_COLORS[LAPTOP]))
    app.select(None)
    assert app.options.selected is None and app.scene._boxes[1].thickness == 3
    app.scene.pick_slot(2)  # a click on the bottle's box in 3D
    assert app.options.selected == 2 and "bottle 0.50" in app.table.detail.content


def test_cache_is_bounded_and_reused(app):
    first = app.show_frame(0)
    app.show_frame(1)
    assert app.show_frame(0) is first  # cached: the same prepared frame
    app.show_frame(3)
    assert len(app.cache) == 2 and 1 not in app.cache


def test_rgbd_sequence_shows_trajectory_and_camera_pose(tmp_path):
    k = Intrinsics(40.0, 40.0, 15.5, 11.5, 32, 24)
    scene = write_box_scene(tmp_path, frames=3, layout="rgbd", intrinsics=k)
    app = App(open_source(scene.root), port=0)
    try:
        app.show_frame(2)
        pose = app.source.camera_to_world[2]
        np.testing.assert_allclose(app.scene._camera.position, pose[:3, 3], atol=1e-9)
        assert app.scene._trajectory is not None and len(app.scene._trajectory.points) == 2
        assert "RGB-D folder" in app.title.content
    finally:
        app.stop()


def test_downsample_keeps_the_budget_and_colours():
    from nocs_studio.frames import Frame

    k = Intrinsics(10.0, 10.0, 4.5, 4.5, 10, 10)
    rgb = np.arange(300, dtype=np.uint8).reshape(10, 10, 3)
    depth = np.ones((10, 10), np.float32)
    depth[0] = 0  # 90 valid pixels
    points, colors, (rows, cols) = downsample_cloud(Frame(rgb, depth, k, "f"), point_budget=30)
    assert len(points) == 30 and points.dtype == np.float32
    assert (rows[0], cols[0]) == (1, 0) and (rows[1], cols[1]) == (1, 3)  # every third valid pixel
    np.testing.assert_array_equal(colors[0], rgb[1, 0])
    np.testing.assert_allclose(points[0], [(0 - 4.5) / 10, (1 - 4.5) / 10, 1.0], atol=1e-6)


def test_object_rows_known_iou_symmetry_and_unmatched():
    extents = np.array([0.6, 0.3, 0.2])
    gt = FrameGroundTruth(
        class_ids=np.array([LAPTOP, BOTTLE]), rts=np.stack([make_transform(np.eye(3), [0, 0, 1.0])] * 2),
        scales=np.stack([extents] * 2), handle_visibility=np.ones(2, int), bboxes=np.zeros((2, 4), int))
    shifted = PredictedObject(LAPTOP, 0.9, make_transform(np.eye(3), [0.1, 0, 1.0]), extents)
    # A bottle is symmetric about y: a turn about y is no rotation error.
    turned = PredictedObject(BOTTLE, 0.8, make_transform(rotation_about_y(0.5), [0, 0, 1.0]), extents)
    stray = PredictedObject(LAPTOP, 0.3, make_transform(np.eye(3), [2.0, 0, 1.0]), extents)
    rows = object_rows([shifted, turned, stray], gt)
    # Overlap along x is 0.6 - 0.1 of 0.6 + 0.1: IoU = 0.5 / 0.7.
    assert rows[0].iou_3d == pytest.approx(0.5 / 0.7, abs=1e-9)
    assert rows[0].translation_error_cm == pytest.approx(10.0) and rows[0].rotation_error_deg == pytest.approx(0.0)
    assert rows[1].gt_index == 1 and rows[1].rotation_error_deg == pytest.approx(0.0, abs=1e-6)
    assert rows[2].gt_index == -1 and np.isnan(rows[2].iou_3d)


def test_run_viewer_prints_url_serves_only_the_app_and_stops(scene, capsys):
    import threading
    import urllib.error
    import urllib.request

    from viewer.serve import run_viewer

    stop = threading.Event()
    thread = threading.Thread(target=run_viewer, args=(scene.root,), daemon=True, kwargs=dict(
        results_dir=scene.results_dir, gts_dir=scene.gts_dir, port=0, stop_event=stop))
    thread.start()
    output = ""
    for _ in range(200):
        output += capsys.readouterr().out
        if "viewer at " in output:
            break
        thread.join(0.05)
    url = output.split("viewer at ", 1)[1].split()[0]
    try:
        assert url.startswith("http://127.0.0.1:")
        assert b"<html" in urllib.request.urlopen(url, timeout=10).read().lower()
        # The HTTP side serves viser's client only: no path reaches files outside it.
        for path in ("/%2e%2e/%2e%2e/%2e%2e/etc/passwd", "/../../etc/passwd", f"/{scene.root}/0000_color.png"):
            try:
                body = urllib.request.urlopen(url + path, timeout=10).read()
            except urllib.error.HTTPError:
                continue
            assert b"root:" not in body and not body.startswith(b"\x89PNG")
    finally:
        stop.set()
        thread.join(10)
    assert not thread.is_alive()


def test_iou_protocol_choice_known_answers_and_table():
    from nocs_studio.geometry import rotation_about_y as ry

    extents = np.array([0.4, 0.2, 0.4])
    gt = FrameGroundTruth(
        class_ids=np.array([LAPTOP]), rts=make_transform(np.eye(3), [0, 0, 1.0])[None], scales=extents[None],
        handle_visibility=np.ones(1, int), bboxes=np.zeros((1, 4), int))
    turned = [PredictedObject(LAPTOP, 0.9, make_transform(ry(np.pi / 4), [0, 0, 1.0]), extents)]
    # A square and its 45-degree turn overlap in an octagon of 2 (sqrt 2 - 1) of the square's area.
    octagon = 2 * (np.sqrt(2) - 1)
    assert object_rows(turned, gt)[0].iou_3d == pytest.approx(octagon / (2 - octagon), abs=1e-6)
    # Axis-aligned: the turned box's bounds are sqrt 2 wider in x and z, holding the GT box.
    assert object_rows(turned, gt, iou_method="fixed")[0].iou_3d == pytest.approx(0.5, abs=1e-6)


def test_protocol_dropdown_recomputes_the_table(app):
    exact = [r.iou_3d for r in app.table._rows]
    app.controls.protocol.value = "fixed"
    fixed = [r.iou_3d for r in app.table._rows]
    assert fixed != exact
    assert fixed == [r.iou_3d for r in object_rows(app.current.predictions.objects, app.current.gt,
                                                    iou_method="fixed")]
    assert f"{fixed[0]:.2f}" in app.table.table.content


def test_playback_advances_and_pauses(app):
    import time

    app.controls.fps.value = 20.0
    app.controls.set_playing(True)
    deadline = time.monotonic() + 5
    while app.frames_shown < 4 and time.monotonic() < deadline:
        time.sleep(0.02)
    app.controls.set_playing(False)
    assert app.frames_shown >= 4 and app.controls.play.label == "Play"
    time.sleep(0.2)
    shown = app.frames_shown
    time.sleep(0.3)
    assert app.frames_shown == shown


def test_nocs_frame_with_depth_of_another_size_is_marked(tmp_path):
    from nocs_studio.io.nocs_files import write_depth

    scene = write_box_scene(tmp_path, frames=2)
    write_depth(scene.root / "0001_depth.png", np.ones((10, 10)))
    source = open_source(scene.root, gts_dir=scene.gts_dir)
    app = App(source, port=0)
    try:
        app.show_frame(1)
        assert "unreadable" in app.controls.status.content and "0001_depth.png" in app.controls.status.content
        assert "10x10" in app.controls.status.content
        app.show_frame(0)
        assert app.current.error is None and app.scene._points.visible
    finally:
        app.stop()


def test_nocs_colours_paint_the_object_points():
    from nocs_studio.frames import Frame, FrameLabels, InstanceLabel
    from viewer.frame_cache import nocs_point_colors

    k = Intrinsics(10.0, 10.0, 1.5, 1.5, 4, 4)
    rgb = np.full((4, 4, 3), 7, np.uint8)
    mask = np.zeros((4, 4), bool)
    mask[2, 1] = True
    nocs = np.zeros((4, 4, 3), np.float32)
    nocs[2, 1] = (1.0, 0.0, 0.5)
    frame = Frame(rgb, np.ones((4, 4), np.float32), k, "f",
                  gt=FrameLabels((InstanceLabel(1, LAPTOP, mask, nocs=nocs),)))
    points, colors, pixels = downsample_cloud(frame, point_budget=100)
    painted = nocs_point_colors(frame, None, colors, pixels)
    index = 2 * 4 + 1
    assert tuple(painted[index]) == (255, 0, 128)
    assert np.all(np.delete(painted, index, axis=0) == 7)
    assert nocs_point_colors(Frame(rgb, np.ones((4, 4), np.float32), k, "g"), None, colors, pixels) is None


def test_nocs_colour_layer_switches_the_cloud_colours(app):
    app.show_frame(0)
    plain = np.array(app.scene._points.colors)
    app.controls.layers["NOCS colours"].value = True
    np.testing.assert_array_equal(app.scene._points.colors, app.current.nocs_colors)
    assert not np.array_equal(plain, app.scene._points.colors)


def test_prefetch_prepares_the_next_frames_once(scene):
    import time

    source = open_source(scene.root, gts_dir=scene.gts_dir)
    app = App(source, port=0, prefetch=2)
    try:
        deadline = time.monotonic() + 10
        while not (1 in app.cache and 2 in app.cache) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert 1 in app.cache and 2 in app.cache and app.cache.prepared_count == 3
        app.show_frame(1)  # served from the prefetched frame, not prepared again
        assert app.current is app.cache.get(1) and app.current.index == 1
        deadline = time.monotonic() + 10
        while 3 not in app.cache and time.monotonic() < deadline:
            time.sleep(0.02)
        assert app.cache.prepared_count == 4  # frame 3 prefetched; 2 was not redone
    finally:
        app.stop()
