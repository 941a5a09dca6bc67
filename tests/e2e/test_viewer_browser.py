"""The viewer in headless Chromium: load, layout at 1280x800, frame changes, boxes, pixels, the NOCS
colour toggle, table selection, two tabs."""

from __future__ import annotations

import io
import time

import numpy as np
import pytest

from nocs_studio.categories import CLASS_COLORS
from polling import DEADLINE_S, image_rects, open_viewer, wait_for_text, wait_until  # tests/e2e/polling.py

pytestmark = pytest.mark.browser


def _wait(predicate, timeout_s=DEADLINE_S):
    return wait_until(predicate, timeout_s)


def test_page_loads_with_controls_and_status(page, viewer_app):
    wait_for_text(page, "scene_1/0000")
    assert page.get_by_role("button", name="Next").is_visible()
    assert viewer_app.server.get_host() == "127.0.0.1"


def _box(page, locator) -> dict:
    return locator.evaluate("e => { const r = e.getBoundingClientRect(); "
                            "return {left: r.left, top: r.top, right: r.right, bottom: r.bottom}; }")


def test_boxes_and_nocs_images_play_and_the_nocs_toggle_show_without_scrolling(page, viewer_app):
    page.wait_for_function("""() => { const imgs = [...document.querySelectorAll('img')];
        return ['RGB + boxes', 'NOCS'].every(name => imgs.some(img => img.complete && img.naturalWidth > 8
            && (img.parentElement?.previousElementSibling?.textContent ?? '').startsWith(name))); }""",
                           polling=50, timeout=DEADLINE_S * 1000)
    rects = image_rects(page)
    shown = {label: r for label, r in rects.items() if label.startswith(("RGB + boxes", "NOCS"))}
    assert len(shown) == 2, rects
    boxes = [_box(page, page.get_by_role("button", name="Play")),
             _box(page, page.get_by_role("checkbox", name="NOCS colours")), *shown.values()]
    width, height = page.viewport_size["width"], page.viewport_size["height"]
    assert (width, height) == (1280, 800)
    for label, box in zip(("Play", "NOCS colours", *shown), boxes):
        assert 0 <= box["top"] and box["bottom"] <= height and box["left"] >= 0 and box["right"] <= width, (label, box)
    for label, box in shown.items():
        assert box["right"] - box["left"] >= 300, (label, box)  # not thumbnails
        assert box["left"] > 800, (label, box)  # in the panel on the right; the 3D view has the rest
    assert page.evaluate("() => window.scrollY") == 0


def test_step_and_slider_change_the_frame(page, viewer_app):
    before = np.array(viewer_app.scene._points.points)
    page.get_by_role("button", name="Next").click()
    assert _wait(lambda: viewer_app.current.index == 1)
    # the index is set before the scene is redrawn: wait for the new points too
    assert _wait(lambda: not np.array_equal(before, viewer_app.scene._points.points))
    wait_for_text(page, "scene_1/0001")
    # The slider itself, by keyboard: one step right.
    page.get_by_role("slider").first.focus()
    page.keyboard.press("ArrowRight")
    assert _wait(lambda: viewer_app.current.index == 2)
    wait_for_text(page, "scene_1/0002")


def test_box_nodes_exist_for_each_detection(page, viewer_app, wait_for_node):
    count = len(viewer_app.current.predictions.objects)
    assert count == 3
    for k in range(count):
        wait_for_node(page, f"/scene/camera/det_{k}")
        wait_for_node(page, f"/scene/camera/gt_{k}")
    wait_for_node(page, "/scene/camera/points")


def test_screenshot_shows_the_box_colours(page, viewer_app, wait_for_node):
    from PIL import Image

    viewer_app.controls.layers["points"].value = False  # only lines carry the class colours now
    try:
        wait_for_node(page, "/scene/camera/det_2")
        page.screenshot()  # warm-up: the first draw waits for the shaders
        time.sleep(1.0)
        shot = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)
    finally:
        viewer_app.controls.layers["points"].value = True
    canvas = shot[150:, 100:840]  # leave out the top-left toast and the control panel docked on the right
    assert canvas.std() > 5, "the 3D view is blank"
    for class_id in (5, 6, 1):  # laptop, mug, bottle
        near = np.abs(canvas - np.array(CLASS_COLORS[class_id])).max(axis=-1) <= 40
        assert near.sum() >= 20, f"no pixels of class {class_id}'s box colour"


def test_one_click_shows_the_points_in_nocs_colours(page, viewer_app, wait_for_node):
    wait_for_node(page, "/scene/camera/points")
    plain = np.array(viewer_app.scene._points.colors)
    toggle = page.get_by_role("checkbox", name="NOCS colours")
    toggle.click()
    assert _wait(lambda: viewer_app.controls.layers["NOCS colours"].value)
    assert _wait(lambda: np.array_equal(viewer_app.scene._points.colors, viewer_app.current.nocs_colors))
    assert not np.array_equal(plain, viewer_app.current.nocs_colors)
    toggle.click()
    assert _wait(lambda: not viewer_app.controls.layers["NOCS colours"].value)
    assert _wait(lambda: np.array_equal(viewer_app.scene._points.colors, plain))


def test_selecting_an_object_fills_the_table(page, viewer_app):
    wait_for_text(page, "laptop")
    page.get_by_role("combobox", name="Select object").click()
    page.get_by_role("option", name="1: mug 0.70").click()
    assert _wait(lambda: viewer_app.options.selected == 1)
    wait_for_text(page, "vs GT 1")
    assert "rot err (deg): 6.0" in page.locator(".object-detail").inner_text()


def test_two_tabs_stay_in_sync(page, browser, viewer_app):
    other = browser.contexts[0].new_page()
    try:
        open_viewer(other, viewer_app)
        page.get_by_role("button", name="Next").click()
        assert _wait(lambda: viewer_app.current.index == 1)
        wait_for_text(other, "scene_1/0001")
    finally:
        other.close()


def _screen_point(viewer_app, camera_point):
    """Pixel of a camera-frame point in the browser's view (the client's camera, OpenCV convention)."""
    import viser.transforms as vtf

    from viewer.scene_panel import _CAMERA_TO_Z_UP

    client = next(iter(viewer_app.server.get_clients().values()))
    world = vtf.SO3(_CAMERA_TO_Z_UP).apply(np.asarray(camera_point, float))
    camera = client.camera
    local = vtf.SO3(camera.wxyz).inverse().apply(world - camera.position)
    height, width = camera.image_height, camera.image_width
    focal = (height / 2) / np.tan(camera.fov / 2)
    return width / 2 + focal * local[0] / local[2], height / 2 + focal * local[1] / local[2]


def test_clicking_a_box_in_3d_selects_it(page, viewer_app, wait_for_node):
    wait_for_node(page, "/scene/camera/det_0_pick")
    assert _wait(lambda: len(viewer_app.server.get_clients()) > 0)
    laptop = viewer_app.current.predictions.objects[0]
    # The client reports its camera asynchronously (late on a loaded machine): project with the
    # latest report and click again if the first click used a stale camera (or came before a
    # busy page had its pick meshes ready).
    for _ in range(20):
        time.sleep(1.0)
        u, v = _screen_point(viewer_app, laptop.rt[:3, 3])
        page.mouse.click(u, v)
        if _wait(lambda: viewer_app.options.selected == 0, timeout_s=5.0):
            break
    assert viewer_app.options.selected == 0, (u, v)
    wait_for_text(page, "vs GT 0")


def test_map_summary_shows_a_plotly_figure(page, viewer_app):
    assert viewer_app.map_panel.wait()
    assert viewer_app.map_panel.report is not None
    page.get_by_text("mAP (frames seen)").first.click()  # the folder starts collapsed
    page.locator(".js-plotly-plot").first.wait_for(timeout=DEADLINE_S * 1000)
    wait_for_text(page, "10deg5cm")
    assert page.locator(".js-plotly-plot .scatterlayer .trace").count() >= 4
