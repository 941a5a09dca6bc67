"""Screenshots of the demo (``nocs-studio demo``) at 1280x800: at start, and after Play once detections arrived.

Not a test (pytest does not collect it): how docs/viewer_demo_start.png and
docs/viewer_demo_playing.png were made::

    python tests/e2e/screenshot_demo.py docs/viewer_demo_start.png docs/viewer_demo_playing.png [FRAMES_TO_PLAY]

It serves the cached demo sequence (built on first use) with the shipped checkpoint as the demo
does, waits for frame 1's detections, takes the first screenshot, clicks Play, lets playback
(which waits for the model) reach ``FRAMES_TO_PLAY`` more frames (default 6), clicks Pause and
takes the second. It prints where the 2D images lie on the page.
"""
import sys
import time

from chromium import Chromium  # tests/e2e/chromium.py
from nocs_studio.demo import demo_sequence
from nocs_studio.io.sources import open_source
from nocs_studio.pipeline import default_checkpoint
from viewer.app import App
from viewer.model_predictions import ModelPredictions

start_png, playing_png = sys.argv[1], sys.argv[2]
frames_to_play = int(sys.argv[3]) if len(sys.argv) > 3 else 6


def wait_until(predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(predicate)
        time.sleep(0.1)


def settle_and_shoot(page, path):
    page.screenshot(timeout=300_000)  # a draw first: the shaders compile on the first one
    time.sleep(2)
    page.evaluate("() => document.querySelectorAll('.mantine-Notification-root, .mantine-Notifications-root')"
                  ".forEach(e => e.remove())")  # the software-rendering toast
    time.sleep(1)
    page.screenshot(path=path, timeout=300_000)
    print("wrote", path)


folder = demo_sequence(progress=True)
model = ModelPredictions(default_checkpoint(), device="cpu")
app = App(open_source(folder), model, port=0)
chromium = Chromium()
page = chromium.first_page(width=1280, height=800)
try:
    page.goto(app.url)
    page.wait_for_function("() => [...document.querySelectorAll('button')].some(b => b.innerText.trim() === 'Play')",
                           polling=50, timeout=300_000)
    wait_until(lambda: model.is_ready(0) and not app.current.predictions.pending, 300)
    page.wait_for_function("() => document.body.innerText.includes('detections:')", polling=50, timeout=60_000)
    print(page.evaluate("""() => [...document.querySelectorAll('img')].filter(i => i.naturalWidth > 8)
        .map(i => { const r = i.getBoundingClientRect(); return [i.naturalWidth, Math.round(r.left), Math.round(r.top),
                    Math.round(r.right), Math.round(r.bottom)]; })"""))
    settle_and_shoot(page, start_png)
    page.get_by_role("button", name="Play").click(timeout=300_000)
    wait_until(lambda: app.current.index >= frames_to_play, 600)
    page.get_by_role("button", name="Pause").click(timeout=300_000)
    wait_until(lambda: not app.controls.playing, 30)
    shown = app.current.index
    page.wait_for_function("(id) => document.body.innerText.includes(id)", arg=app.current.frame_id,
                           polling=50, timeout=60_000)
    print("paused on frame", shown + 1, app.controls.status.content.replace("\n", " "))
    settle_and_shoot(page, playing_png)
finally:
    chromium.close()
    app.stop()
