"""``view`` on a generated REAL275-layout sequence in headless Chromium: GT boxes, world frame,
trajectory, and detections of a (random-weight) model run in the background."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def sequence_app(tmp_path_factory):
    from nocs_studio.synth.sequence import generate_sequence
    from viewer.app import App
    from nocs_studio.io.sources import open_source

    torch = pytest.importorskip("torch")
    from nocs_studio.model import build_model, save_checkpoint
    from viewer.model_predictions import ModelPredictions

    out = tmp_path_factory.mktemp("sequence")
    folder = generate_sequence(out, frames=3, scale=0.25, num_objects=3, seed=0)
    torch.manual_seed(0)
    save_checkpoint(out / "tiny.pt", build_model("cpu", min_size=120, max_size=160, box_score_thresh=0.0,
                                                 box_detections_per_img=3))
    model = ModelPredictions(out / "tiny.pt", device="cpu")
    app = App(open_source(folder), model, port=0, point_budget=5000, prefetch=0)
    yield app
    app.stop()


def test_generated_sequence_shows_trajectory_and_gt_boxes(browser, sequence_app, wait_for_node):
    app = sequence_app
    # The sequence's poses.txt and GT pickles were found without being named.
    assert app.source.camera_to_world is not None and len(app.source.camera_to_world) == 3
    assert app.current.gt is not None and len(app.current.gt) >= 1
    tab = browser.contexts[0].new_page()
    try:
        tab.set_viewport_size({"width": 1280, "height": 800})
        tab.goto(app.url)
        tab.get_by_role("button", name="Play").wait_for(timeout=20_000)
        for name in ("/scene/trajectory", "/scene/world", "/scene/camera/points", "/scene/camera/gt_0"):
            wait_for_node(tab, name)
        # The model's detections arrive from the background thread and reach the page.
        assert app.predictions.wait_idle(60)
        assert len(app.current.predictions.objects) > 0
        wait_for_node(tab, "/scene/camera/det_0")
        wait_for_node(tab, "/scene/camera/det_0_shape")
        tab.get_by_text("1 frames done").first.wait_for(timeout=10_000)
        app.show_frame(2)
        tab.get_by_text("scene_1/0002").first.wait_for(timeout=10_000)
        assert app.predictions.wait_idle(60)
        tab.get_by_text("2 frames done").first.wait_for(timeout=10_000)
        # The camera node follows the frame's camera-to-world pose.
        np.testing.assert_allclose(app.scene._camera.position, app.source.camera_to_world[2][:3, 3], atol=1e-9)
    finally:
        tab.close()
