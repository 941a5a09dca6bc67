"""``nocs-studio demo`` in-process, in headless Chromium: it builds the cached sequence, serves it
with the given checkpoint, prints the URL, the model's progress and boxes reach the page, and
Ctrl-C stops it."""

from __future__ import annotations

import ctypes
import re
import socket
import threading
import time

import pytest

from polling import DEADLINE_S, open_viewer, wait_for_text, wait_until  # tests/e2e/polling.py

pytestmark = pytest.mark.browser


def _ctrl_c(thread: threading.Thread) -> None:
    """Raise KeyboardInterrupt in ``thread`` the way SIGINT does in the main thread (at its next bytecode)."""
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread.ident), ctypes.py_object(KeyboardInterrupt))


def _wait_for_url(capsys, thread: threading.Thread, timeout_s: float) -> str:
    out = ""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and thread.is_alive():
        out += capsys.readouterr().out
        found = re.search(r"viewer at (http://127\.0\.0\.1:\d+)", out)
        if found:
            return found.group(1)
        time.sleep(0.2)
    pytest.fail(f"the demo printed no URL (alive: {thread.is_alive()}); stdout: {out!r}")


def test_demo_serves_the_sequence_with_the_model_and_stops_on_ctrl_c(browser, tmp_path, monkeypatch, capsys,
                                                                      wait_for_node):
    torch = pytest.importorskip("torch")
    import viewer.app
    from nocs_studio import demo
    from nocs_studio.cli import main
    from nocs_studio.model import build_model, save_checkpoint

    apps = []

    class RecordedApp(viewer.app.App):  # the app the command builds, to wait on its state
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            apps.append(self)

    monkeypatch.setattr(viewer.app, "App", RecordedApp)
    monkeypatch.setattr(demo, "DEMO_SCALE", 0.25)  # the demo's recipe at 160x120
    torch.manual_seed(0)
    checkpoint = tmp_path / "tiny.pt"  # random weights that detect anything: the plumbing is the point
    save_checkpoint(checkpoint, build_model("cpu", min_size=120, max_size=160, box_score_thresh=0.0,
                                            box_detections_per_img=3))
    result: dict = {}
    thread = threading.Thread(target=lambda: result.update(rc=main([
        "demo", "--cache", str(tmp_path / "cache"), "--frames", "2", "--model", str(checkpoint), "--port", "0",
        "--device", "cpu"])), daemon=True)
    thread.start()
    tab = None
    try:
        url = _wait_for_url(capsys, thread, timeout_s=600)
        (app,) = apps
        assert app.url == url
        tab = browser.contexts[0].new_page()
        tab.set_viewport_size({"width": 1280, "height": 800})
        open_viewer(tab, app)
        wait_for_text(tab, "scene_1/0000")
        for name in ("/scene/trajectory", "/scene/camera/gt_0"):  # the sequence's poses and GT were found
            wait_for_node(tab, name)
        # The checkpoint runs over both frames in the background; its progress and boxes reach the browser.
        assert wait_until(lambda: app.predictions.state().done == 2, DEADLINE_S)
        wait_for_text(tab, "2/2 frames ready")
        assert app.controls.score.value == pytest.approx(0.5)  # the default; random weights score lower
        app.controls.score.value = 0.0
        wait_for_node(tab, "/scene/camera/det_0")
        wait_for_node(tab, "/scene/camera/det_0_shape")
        wait_for_text(tab, "tiny.pt")  # the Model panel names the checkpoint
    finally:
        if tab is not None:
            tab.close()
        if thread.is_alive():
            _ctrl_c(thread)
        thread.join(60)
    assert not thread.is_alive() and result == {"rc": 0}
    port = int(url.rsplit(":", 1)[1])
    with pytest.raises(ConnectionRefusedError), socket.create_connection(("127.0.0.1", port), timeout=5):
        pass  # the server is gone: nothing listens on its port
    assert (tmp_path / "cache" / f"demo-v{demo.DEMO_VERSION}" / "2f-160x120" / "real" / "test" / "scene_1").is_dir()
