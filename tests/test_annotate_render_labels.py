"""Label rendering and propagation: the CAMERA engine's labels, occlusion by measured depth, overrides."""

from __future__ import annotations

import numpy as np
import pytest

from annotate.object_model import ObjectModel, load_scan
from annotate.propagate import label_objects, propagate
from annotate.render_labels import LabelObject, LabelRenderer
from annotate.sequence_eval import truth_objects
from annotate.sim_scan import look_at
from annotate.store import LabelStore
from nocs_studio.categories import MUG
from nocs_studio.geometry import REAL275_INTRINSICS, ObjectPose, make_transform, rotation_about_y
from nocs_studio.io.dataset import open_nocs_sequence
from nocs_studio.synth.materials import Finish, Material
from nocs_studio.synth.render import SceneObject, render
from nocs_studio.synth.shading import Lighting
from nocs_studio.synth.shapes import make_shape

INTRINSICS = REAL275_INTRINSICS.scaled(0.5)


def _objects() -> list[LabelObject]:
    out = []
    for i, class_id in enumerate([1, 2, 3, 4, 6]):
        shape = make_shape(class_id, 3 + i)
        pose = make_transform(rotation_about_y(0.7 * i + 0.3), [(i - 2) * 0.12, shape.scale_m * shape.extents[1] / 2, 0.04 * i])
        out.append(LabelObject(i + 1, class_id, ObjectModel(shape, shape.scale_m * shape.extents, "test"), pose, f"o{i}"))
    return out


CAMERA = look_at(np.array([0.15, 0.45, -0.6]), np.array([0.0, 0.05, 0.0]))


def _engine_rendering(objects: list[LabelObject], camera_to_world: np.ndarray):
    """The CAMERA engine's rendering of the same objects (the reference labels)."""
    world_to_camera = np.linalg.inv(camera_to_world)
    scene = []
    for obj in objects:
        pose = world_to_camera @ obj.world_pose
        shape = obj.model.shape
        material = Material(tuple(Finish((0.5, 0.5, 0.5)) for _ in shape.part_names))
        scene.append(SceneObject(shape, ObjectPose(obj.class_id, pose[:3, :3], pose[:3, 3], shape.scale_m, shape.extents),
                                 material, obj.instance_id))
    return render(scene, INTRINSICS, lighting=Lighting((), np.full(3, 0.3), np.array([0.0, -1.0, 0.0])))


def test_labels_equal_the_camera_engines_labels():
    objects = _objects()
    reference = _engine_rendering(objects, CAMERA)
    labels = LabelRenderer(objects, INTRINSICS).render(CAMERA)
    assert all(reference.pixel_counts[o.instance_id] > 100 for o in objects)  # every object shows
    np.testing.assert_array_equal(labels.instance_ids, reference.instance_ids)
    np.testing.assert_allclose(labels.nocs, reference.nocs, atol=1e-3)
    np.testing.assert_allclose(labels.depth_m, reference.object_depth_m, atol=1e-4)
    mug = next(i for i, o in enumerate(objects) if o.class_id == MUG)
    assert labels.poses[mug].handle_visible == reference.handle_visible(objects[mug].instance_id)
    for obj, pose in zip(objects, labels.poses):  # the camera-frame pose maps the NOCS box onto the object
        expected = np.linalg.inv(CAMERA) @ obj.world_pose
        np.testing.assert_allclose(pose.rotation, expected[:3, :3], atol=1e-9)
        assert pose.scale == pytest.approx(obj.model.shape.scale_m)


def test_measured_depth_in_front_occludes_and_noise_behind_does_not():
    objects = _objects()
    renderer = LabelRenderer(objects, INTRINSICS)
    clean = renderer.render(CAMERA)
    rng = np.random.default_rng(0)
    # the object's own surface measured with 3 mm noise: nothing is occluded
    noisy = np.where(clean.depth_m > 0, clean.depth_m + rng.normal(0, 0.003, clean.depth_m.shape), 0.0)
    same = renderer.render(CAMERA, measured_depth_m=noisy.astype(np.float32))
    np.testing.assert_array_equal(same.instance_ids, clean.instance_ids)
    # something 10 cm in front of the objects over the left half of the image
    occluder = np.where(clean.depth_m > 0, clean.depth_m - 0.1, 0.0).astype(np.float32)
    occluder[:, INTRINSICS.width // 2:] = 0.0
    hidden = renderer.render(CAMERA, measured_depth_m=occluder)
    assert not hidden.instance_ids[:, : INTRINSICS.width // 2].any()
    np.testing.assert_array_equal(hidden.instance_ids[:, INTRINSICS.width // 2:], clean.instance_ids[:, INTRINSICS.width // 2:])
    assert sum(hidden.occluded_counts) == np.count_nonzero(clean.instance_ids[:, : INTRINSICS.width // 2])


def test_a_hidden_mug_handle_is_not_visible():
    objects = _objects()
    mug = next(i for i, o in enumerate(objects) if o.class_id == MUG)
    renderer = LabelRenderer([objects[mug]], INTRINSICS)
    seen = renderer.render(CAMERA)
    assert seen.poses[0].handle_visible
    handle = objects[mug].model.shape.part_faces("handle")
    assert handle.any()
    # occlude the handle's side: the +x half of the mug in its own frame
    from nocs_studio.geometry import backproject_image, transform_points

    points = transform_points(CAMERA, backproject_image(seen.depth_m, INTRINSICS).reshape(-1, 3))
    local = transform_points(np.linalg.inv(objects[mug].world_pose), points).reshape(seen.depth_m.shape + (3,))
    front = np.where((seen.depth_m > 0) & (local[..., 0] > 0), seen.depth_m - 0.05, 0).astype(np.float32)
    half = renderer.render(CAMERA, measured_depth_m=front)
    assert half.pixel_counts[0] > 0 and not half.poses[0].handle_visible


@pytest.fixture(scope="module")
def sequence_and_truth(tiny_sequence):
    sequence = open_nocs_sequence(tiny_sequence / "real" / "test" / "scene_1", gts_dir=tiny_sequence / "gts")
    return sequence, truth_objects(list(sequence), sequence.camera_to_world)


def test_propagating_the_true_poses_reproduces_the_generators_masks_and_nocs(tiny_sequence, sequence_and_truth):
    sequence, truths = sequence_and_truth
    objects = [LabelObject(t.instance_id, t.class_id, load_scan(tiny_sequence / "obj_models" / "real_test" / f"{t.model_id}.obj",
                                                                 class_id=t.class_id), t.world_pose, t.model_id)
               for t in truths]
    ious, errors, handles = [], [], []
    for _, frame, labels in propagate(objects, sequence, sequence.camera_to_world):
        for obj, pose in zip(objects, labels.poses):
            inst = next(i for i in frame.gt.instances if i.instance_id == obj.instance_id)
            mine = labels.instance_ids == obj.instance_id
            if inst.mask.any():
                ious.append(np.count_nonzero(mine & inst.mask) / np.count_nonzero(mine | inst.mask))
                both = mine & inst.mask
                errors.append(np.abs(labels.nocs[both] - inst.nocs[both]).mean())
                np.testing.assert_allclose(pose.rt, inst.pose.rt, atol=1e-6)  # world pose -> this frame's GT pose
                if obj.class_id == MUG:
                    handles.append(pose.handle_visible == inst.pose.handle_visible)
    # the generator's masks include the distractors' occlusion, which only the noisy depth tells
    assert np.mean(ious) > 0.97
    assert np.mean(errors) < 0.01  # coord PNGs are 8-bit: 1/255 steps
    assert np.mean(handles) >= 0.75


def test_per_frame_overrides_move_the_object_in_that_frame_only(tmp_path, sequence_and_truth):
    sequence, truths = sequence_and_truth
    truth = max(truths, key=lambda t: np.prod(t.size_m))
    store = LabelStore.open(tmp_path / "project", sequence="generated")
    oid = store.add_object(class_id=truth.class_id, world_pose=truth.world_pose, size_m=truth.size_m, instance_name="big")
    moved = truth.world_pose.copy()
    moved[:3, 3] += 0.5  # out of the way
    frame_id = sequence.frame_ids[2]
    store.set_object_frame(oid, frame_id, world_pose=moved)
    labels = store.labels
    objects = label_objects(labels)
    assert objects[0].name == "big" and not objects[0].model.is_scan
    counts = {index: rendered.pixel_counts[0] for index, _, rendered in
              propagate(objects, sequence, sequence.camera_to_world, labels=labels)}
    assert counts[2] == 0 and all(counts[i] > 0 for i in counts if i != 2)
    store.close()
