"""Headless Chromium attached over CDP (see ../shared/BROWSER_TESTS.md), and a viewer to point it at.

Chromium is started by us (Playwright's own launch adds flags that break it here) and skipped
with a reason when it or playwright is missing. viser internals used by the tests live in
``scene_node_exists`` only, so a viser upgrade changes one place.

Waits are on the app's state rather than short fixed timeouts: the server's list of clients, a
DOM condition polled every 50 ms (the default animation-frame polling stalls headless), or a
Python-side predicate (``polling.wait_until``). Each ends as soon as its condition holds, so the
deadline (``polling.DEADLINE_S``) is generous: on a loaded machine the first page load and its
shaders take minutes.
"""

from __future__ import annotations

import pytest

from chromium import Chromium, chromium_binary  # tests/e2e/chromium.py
from polling import DEADLINE_S, open_viewer, wait_for_text  # tests/e2e/polling.py


@pytest.fixture(scope="session")
def browser():
    """A Playwright browser connected to a headless Chromium of our own."""
    if chromium_binary() is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    try:
        chromium = Chromium()
    except RuntimeError as exc:
        pytest.skip(str(exc))
    try:
        yield chromium.browser
    finally:
        chromium.close()


@pytest.fixture(scope="session")
def viewer_app(tmp_path_factory):
    """The viewer on a 4-frame REAL275-layout box scene (320x240) with GT and results."""
    from nocs_studio.geometry import REAL275_INTRINSICS
    from viewer.app import App
    from viewer.box_scene import write_box_scene
    from viewer.predictions import ResultsPredictions
    from nocs_studio.io.sources import open_source

    scene = write_box_scene(tmp_path_factory.mktemp("e2e"), frames=4, intrinsics=REAL275_INTRINSICS.scaled(0.5))
    source = open_source(scene.root, gts_dir=scene.gts_dir)
    app = App(source, ResultsPredictions(scene.results_dir, source.frame_ids), port=0, point_budget=20_000)
    yield app
    app.stop()


@pytest.fixture(scope="session")
def shared_tab(browser, viewer_app):
    """One tab on the viewer for all tests (each new tab costs seconds of shader compiling)."""
    tab = browser.contexts[0].new_page()
    tab.set_viewport_size({"width": 1280, "height": 800})
    open_viewer(tab, viewer_app)
    yield tab
    tab.close()


@pytest.fixture()
def page(shared_tab, viewer_app):
    """The shared tab with the app back on frame 0, nothing selected, the layers and threshold as at start."""
    viewer_app.controls.set_playing(False)
    from viewer.display import DEFAULT_SCORE_THRESHOLD, LAYERS_OFF_AT_START

    for name, box in viewer_app.controls.layers.items():
        box.value = name not in LAYERS_OFF_AT_START
    viewer_app.controls.score.value = DEFAULT_SCORE_THRESHOLD
    viewer_app.show_frame(0)
    viewer_app.select(None)
    wait_for_text(shared_tab, "scene_1/0000")
    return shared_tab


def scene_node_exists(page, name: str, *, timeout_ms: float = DEADLINE_S * 1000) -> None:
    """Wait until the client has mounted the scene node ``name`` (viser-internal lookup)."""
    page.wait_for_function(
        "(name) => !!window.__viserMutable?.nodeRefFromName?.[name]", arg=name, polling=50, timeout=timeout_ms)


@pytest.fixture()
def wait_for_node():
    """``wait_for_node(page, name)``: see ``scene_node_exists``."""
    return scene_node_exists
