"""The annotation mode in headless Chromium: open a sequence, add an object by a click in 3D, refine,
export; the export opens with the project's NOCS reader and trains for two steps with ``nocs-studio train``."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from annotate.sequence_eval import _interior_pixel, truth_objects
from nocs_studio.categories import MUG
from nocs_studio.geometry import backproject, transform_points
from nocs_studio.io.dataset import open_nocs_dataset, open_nocs_sequence
from polling import DEADLINE_S, open_viewer, wait_for_text, wait_until  # tests/e2e/polling.py

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _wait(predicate, timeout_s=DEADLINE_S):
    return wait_until(predicate, timeout_s)


@pytest.fixture()
def annotation(tiny_sequence, tmp_path):
    """The annotation app on the tiny sequence with a new project, and the mug to click in frame 0."""
    from annotate.session import AnnotationSession
    from viewer.annotation_app import AnnotationApp

    folder = tiny_sequence / "real" / "test" / "scene_1"
    sequence = open_nocs_sequence(folder, gts_dir=tiny_sequence / "gts")
    frames = list(sequence)
    mug = next(t for t in truth_objects(frames, sequence.camera_to_world) if t.class_id == MUG)
    app = AnnotationApp(AnnotationSession.open(folder, project_dir=tmp_path / "project"), port=0,
                        point_budget=20_000)
    app.show_frame(mug.best_frame)
    inst = next(i for i in frames[mug.best_frame].gt.objects() if i.instance_id == mug.instance_id)
    yield app, mug, frames[mug.best_frame], _interior_pixel(inst.mask)
    app.stop()


def _screen_pixel(app, world_point):
    """Where the browser draws a world point: through the client's own camera (pinhole, OpenCV axes)."""
    import viser.transforms as vtf

    client = next(iter(app.server.get_clients().values()))
    camera = client.camera
    local = vtf.SO3(camera.wxyz).inverse().apply(app.scene.to_display_point(world_point) - camera.position)
    focal = (camera.image_height / 2) / np.tan(camera.fov / 2)
    return (camera.image_width / 2 + focal * local[0] / local[2], camera.image_height / 2 + focal * local[1] / local[2],
            camera.image_width)


def test_click_refine_export_then_train(browser, annotation, wait_for_node, tmp_path):
    app, mug, frame, (u, v) = annotation
    tab = browser.contexts[0].new_page()
    try:
        tab.set_viewport_size({"width": 1280, "height": 800})
        open_viewer(tab, app, buttons=("Add by click",))
        wait_for_node(tab, "/annotation/points")
        tab.screenshot()  # warm-up: the first draw waits for the shaders
        assert _wait(lambda: len(app.server.get_clients()) > 0)
        time.sleep(0.5)  # let the client report its camera

        # the class, then arm the click, both through the page
        tab.get_by_role("combobox", name="Class").click()
        tab.get_by_role("option", name="mug").click()
        assert _wait(lambda: app.objects.object_class.value == "mug")
        tab.get_by_role("button", name="Add by click").click()
        assert _wait(lambda: app.armed)

        # the mug's surface point under its interior pixel, where the browser shows it
        points, (rows, cols) = backproject(frame.depth_m, frame.intrinsics)
        at = int(np.flatnonzero((rows == v) & (cols == u))[0])
        world = transform_points(app.session.reconstruction.camera_to_world[app.frame_index], points[at:at + 1])[0]
        x, y, width = _screen_pixel(app, world)
        assert 0 < x < width - 420 and 0 < y < 800, (x, y)  # on the canvas, left of the control panel
        tab.mouse.click(x, y)
        assert _wait(lambda: len(app.store.labels.objects) == 1), app.message
        oid = next(iter(app.store.labels.objects))
        label = app.store.labels.objects[oid]
        assert label.class_id == MUG and np.linalg.norm(label.world_pose[:3, 3] - mug.world_pose[:3, 3]) < 0.015
        wait_for_text(tab, f"added {oid}")
        wait_for_node(tab, "/annotation/obj_0")

        # refine the selected object, then export to a folder typed into the page
        version = app.store.version
        tab.get_by_role("button", name="Refine").click()
        assert _wait(lambda: app.store.version > version), app.message
        wait_for_text(tab, f"refined {oid}")
        out = tmp_path / "exported"
        # viser's text inputs carry no accessible name: the input in the row of the label
        folder_input = tab.get_by_text("Export folder", exact=True).locator("xpath=../../..").locator("input")
        assert folder_input.input_value() == app.export_panel.folder.value
        folder_input.fill(str(out))
        folder_input.press("Enter")
        assert _wait(lambda: app.export_panel.folder.value == str(out))
        tab.get_by_role("button", name="Export").click()
        wait_for_text(tab, "exported 8 frames, 1 objects")
    finally:
        tab.close()

    dataset = open_nocs_dataset(out, gts_dir=out / "gts")
    assert len(dataset) == 8
    instance = dataset[app.frame_index].gt.instances[0]
    assert instance.class_id == MUG and instance.mask.sum() > 50 and instance.pose is not None

    config = tmp_path / "tiny.json"
    config.write_text(json.dumps({"model_overrides": {"min_size": 120, "max_size": 160}, "warmup_steps": 0,
                                  "log_every": 1, "checkpoint_every": 100,
                                  "stages": [{"layers": "all", "lr": 0.01, "steps": 2}]}))
    run = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "nocs_studio.cli", "train", "--config", str(config), "--real",
                           str(out), "--out", str(run), "--threads", "1", "--device", "cpu"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    log = [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines()]
    losses = [e for e in log if "loss" in e]
    assert [e["step"] for e in losses] == [1, 2] and all(np.isfinite(e["loss"]) for e in losses)
    assert all(e["loss_nocs"] > 0 for e in losses)  # the exported NOCS maps are training targets
    assert (run / "model.pt").is_file()
