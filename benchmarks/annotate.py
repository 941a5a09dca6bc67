"""``nocs-studio bench annotate``: label propagation and rendering speed at 640x480 for 5 objects.

Data: five CAMERA-engine shapes (bottle, bowl, camera, can, mug) standing on a table in the world
frame, a camera orbiting them (``annotate.sim_scan.orbit_trajectory``, REAL275 camera at 640x480),
and per frame a measured depth (the objects' rendered depth with 3 mm noise, a quarter of the
image 5 cm nearer, so the occlusion test runs on real work).

Figure: frames per second of ``LabelRenderer.render`` (world pose to the frame, instance ids, NOCS,
depth test against the measured depth, handle visibility) over 100 (quick: 20) frames of the orbit.
Baseline, in the same run: the CAMERA engine's renderer (``nocs_studio.synth.render.render``) on the
same objects, per frame: it builds the scene in the frame's camera frame and shades the colour (no
lights, no background), over 10 (quick: 3) frames. The two give the same labels
(``tests/test_annotate_render_labels.py``).
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks import goal

GOAL = {"frames_per_s": 30.0}


def _objects():
    from annotate.object_model import ObjectModel
    from annotate.render_labels import LabelObject
    from nocs_studio.geometry import make_transform, rotation_about_y
    from nocs_studio.synth.shapes import make_shape

    out = []
    for i, class_id in enumerate([1, 2, 3, 4, 6]):
        shape = make_shape(class_id, 3 + i)
        angle = 2 * np.pi * i / 5
        centre = [0.17 * np.cos(angle), shape.scale_m * shape.extents[1] / 2, 0.17 * np.sin(angle)]
        out.append(LabelObject(i + 1, class_id, ObjectModel(shape, shape.scale_m * shape.extents, "bench"),
                               make_transform(rotation_about_y(0.9 * i), centre), f"object_{i}"))
    return out


def run(*, quick: bool) -> dict:
    from annotate.render_labels import LabelRenderer
    from annotate.sim_scan import orbit_trajectory
    from nocs_studio.geometry import REAL275_INTRINSICS
    from nocs_studio.synth.materials import Finish, Material
    from nocs_studio.synth.render import SceneObject, render
    from nocs_studio.synth.shading import Lighting

    frames, baseline_frames = (20, 3) if quick else (100, 10)
    intrinsics = REAL275_INTRINSICS
    objects = _objects()
    trajectory = orbit_trajectory(frames, seed=1)
    renderer = LabelRenderer(objects, intrinsics)
    rng = np.random.default_rng(0)
    measured = []
    for pose in trajectory:  # set up outside the timing: the frames' depth is read from disk in real use
        depth = renderer.render(pose).depth_m
        noisy = np.where(depth > 0, depth + rng.normal(0, 0.003, depth.shape), 0.0).astype(np.float32)
        noisy[: intrinsics.height // 2, : intrinsics.width // 2] -= np.where(
            noisy[: intrinsics.height // 2, : intrinsics.width // 2] > 0, 0.05, 0.0).astype(np.float32)
        measured.append(noisy)
    visible = []
    start = time.perf_counter()
    for pose, depth in zip(trajectory, measured):
        labels = renderer.render(pose, measured_depth_m=depth)
        visible.append(sum(labels.pixel_counts))
    figure = frames / (time.perf_counter() - start)

    lighting = Lighting((), np.full(3, 0.3), np.array([0.0, -1.0, 0.0]))
    materials = [Material(tuple(Finish((0.5, 0.5, 0.5)) for _ in o.model.shape.part_names)) for o in objects]
    render([SceneObject(objects[0].model.shape, objects[0].pose_in(trajectory[0]), materials[0], 1)], intrinsics,
           lighting=lighting)  # warm-up (open3d initialisation)
    start = time.perf_counter()
    for pose in trajectory[:baseline_frames]:
        scene = [SceneObject(o.model.shape, o.pose_in(pose), m, o.instance_id) for o, m in zip(objects, materials)]
        render(scene, intrinsics, lighting=lighting)
    baseline = baseline_frames / (time.perf_counter() - start)
    return {
        "figure": {"frames_per_s": round(figure, 1), "ms_per_frame": round(1000 / figure, 1)},
        "baseline": {"frames_per_s": round(baseline, 1), "ms_per_frame": round(1000 / baseline, 1),
                     "what": "nocs_studio.synth.render.render per frame (scene rebuilt in the camera frame, colour shaded)"},
        "ratio": round(figure / baseline, 1),
        "goals": [goal("label rendering at 640x480, 5 objects", figure, at_least=GOAL["frames_per_s"], unit="frames/s")],
        "frames": frames,
        "baseline_frames": baseline_frames,
        "image": f"{intrinsics.width}x{intrinsics.height}",
        "objects": len(objects),
        "mean_visible_pixels": round(float(np.mean(visible))),
    }
