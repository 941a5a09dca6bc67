"""Screenshot of the viewer on a generated REAL275-layout sequence (GT boxes, world frame, trajectory).

Not a test (pytest does not collect it): how docs/viewer_real275_sequence_gt.png was made::

    nocs-studio generate --sequence ...   # or nocs_studio.synth.sequence.generate_sequence(OUT, frames=24,
                                          #    scale=1.0, num_objects=5)
    python tests/e2e/screenshot_sequence.py OUT/real/test/scene_1 docs/viewer_real275_sequence_gt.png 12 1.05 0.7

and docs/viewer_demo_model.png (the shipped checkpoint on the demo sequence)::

    python tests/e2e/screenshot_sequence.py "$(python -c 'from nocs_studio.demo import demo_sequence; print(demo_sequence())')" \
        docs/viewer_demo_model.png 36 0.75 0.5 nocs_studio/data/models/nocs_cpu.pt

Arguments: scene folder, output PNG, frame, the view's distance back from the objects and its
height above them (metres, along the world's z up), and optionally a checkpoint to run.
"""
import sys
import time

import numpy as np

from chromium import Chromium  # tests/e2e/chromium.py
from nocs_studio.io.sources import open_source
from viewer.app import App

folder, out, frame = sys.argv[1], sys.argv[2], int(sys.argv[3])
predictions = None
if len(sys.argv) > 6:
    from viewer.model_predictions import ModelPredictions

    predictions = ModelPredictions(sys.argv[6], device="cpu")
app = App(open_source(folder), predictions=predictions, port=0, point_budget=120_000, prefetch=0)
if predictions is not None:
    app.controls.score.value = 0.5  # the confident detections, as a user would look at them
app.show_frame(frame)
chromium = Chromium()
page = chromium.first_page(width=1400, height=860)
page.goto(app.url)
page.get_by_role("button", name="Play").wait_for(timeout=30_000)
first_node = "/scene/camera/det_0" if predictions is not None else "/scene/camera/gt_0"
page.wait_for_function(f"() => !!window.__viserMutable?.nodeRefFromName['{first_node}']", polling=50, timeout=120_000)
page.screenshot()
import viser.transforms as vtf
from viewer.scene_panel import _CAMERA_TO_Z_UP
to_scene = vtf.SO3(_CAMERA_TO_Z_UP)
poses = app.source.camera_to_world
gt = app.current.gt
objects_world = (poses[frame][:3, :3] @ gt.rts[:, :3, 3].T).T + poses[frame][:3, 3]
centre = to_scene.apply(objects_world.mean(axis=0))
cams = to_scene.apply(poses[:, :3, 3])
away = cams.mean(axis=0) - centre
away[1] = 0
away /= np.linalg.norm(away)
up = to_scene.apply(np.array([0.0, 0.0, 1.0]))
position = centre + float(sys.argv[4]) * away + float(sys.argv[5]) * up
for client in app.server.get_clients().values():
    client.camera.up_direction = tuple(up)
    client.camera.position = tuple(position)
    client.camera.look_at = tuple(centre)
time.sleep(3)
# close the software-rendering toast if any
try:
    page.locator("button.mantine-Notification-closeButton, .mantine-Notification-root button").first.click(timeout=2000)
except Exception:
    pass
time.sleep(1)
page.evaluate("() => document.querySelectorAll('.mantine-Notification-root, .mantine-Notifications-root').forEach(e => e.remove())")
time.sleep(0.5)
page.screenshot(path=out)
chromium.close()
app.stop()
print("wrote", out)
