"""``view`` on a generated REAL275-layout sequence in headless Chromium: GT boxes, world frame,
trajectory, and detections of a (random-weight) model run ahead in the background, with its
progress ("k/N frames ready") and playback that waits for it, driven from the page."""

from __future__ import annotations

import numpy as np
import pytest

from polling import open_viewer, wait_for_text, wait_until  # tests/e2e/polling.py

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def sequence_app(tmp_path_factory):
    from nocs_studio.io.sources import open_source
    from nocs_studio.synth.sequence import generate_sequence
    from viewer.app import App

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
    app.controls.score.value = 0.0  # random weights score low: show every detection
    yield app
    app.stop()


def test_generated_sequence_shows_trajectory_gt_boxes_and_the_model_progress(browser, sequence_app, wait_for_node):
    app = sequence_app
    # The sequence's poses.txt and GT pickles were found without being named.
    assert app.source.camera_to_world is not None and len(app.source.camera_to_world) == 3
    assert app.current.gt is not None and len(app.current.gt) >= 1
    tab = browser.contexts[0].new_page()
    try:
        tab.set_viewport_size({"width": 1280, "height": 800})
        open_viewer(tab, app)
        for name in ("/scene/trajectory", "/scene/world", "/scene/camera/points", "/scene/camera/gt_0"):
            wait_for_node(tab, name)
        # The model runs over the whole sequence in the background; its boxes and progress reach the page.
        assert app.predictions.wait_idle(600)
        posed = [i for i in range(3) if app.cache.get(i).predictions.objects]  # random weights: some fits fail
        assert posed, [app.cache.get(i).predictions.unposed for i in range(3)]
        app.show_frame(posed[0])
        wait_for_node(tab, "/scene/camera/det_0")
        wait_for_node(tab, "/scene/camera/det_0_shape")
        wait_for_text(tab, "3/3 frames ready")
        # Play from the page: every frame is ready, so it steps on; Pause from the page.
        shown = app.frames_shown
        tab.get_by_role("button", name="Play").click()
        assert wait_until(lambda: app.frames_shown >= shown + 2, 300)
        tab.get_by_role("button", name="Pause").click()
        assert wait_until(lambda: not app.controls.playing, 300)
        app.show_frame(2)
        wait_for_text(tab, "scene_1/0002")
        # The camera node follows the frame's camera-to-world pose.
        np.testing.assert_allclose(app.scene._camera.position, app.source.camera_to_world[2][:3, 3], atol=1e-9)
    finally:
        tab.close()
