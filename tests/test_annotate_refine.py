"""Refinement: ICP of a scan (or a template) recovers a generated object's pose and size; units checked."""

from __future__ import annotations

import numpy as np
import pytest

from annotate.object_model import category_template, load_scan
from annotate.reconstruct import reconstruct
from annotate.refine import refine_object
from annotate.sequence_eval import truth_objects
from nocs_studio.categories import CAN, LAPTOP, MUG, is_symmetric
from nocs_studio.errors import DataError
from nocs_studio.geometry import make_transform, rotation_about_y, rotation_angle_deg
from nocs_studio.io.dataset import open_nocs_sequence
from nocs_studio.synth.writer import obj_bytes


@pytest.fixture(scope="module")
def scene(tiny_sequence):
    sequence = open_nocs_sequence(tiny_sequence / "real" / "test" / "scene_1", gts_dir=tiny_sequence / "gts")
    frames = list(sequence)
    return tiny_sequence, reconstruct(sequence), truth_objects(frames, sequence.camera_to_world)


def _perturbed(pose: np.ndarray, *, yaw_deg: float, shift_m: np.ndarray) -> np.ndarray:
    return make_transform(np.eye(3), shift_m) @ pose @ make_transform(rotation_about_y(np.radians(yaw_deg)), np.zeros(3))


def _rotation_error(estimate: np.ndarray, truth: np.ndarray, class_id: int) -> float:
    if is_symmetric(class_id):
        return float(np.degrees(np.arccos(np.clip(estimate[:3, 1] @ truth[:3, 1], -1, 1))))
    return float(rotation_angle_deg(estimate[:3, :3], truth[:3, :3]))


def test_scan_icp_recovers_the_pose_from_a_perturbed_start(scene):
    root, rec, truths = scene
    for truth in truths:
        scan = load_scan(root / "obj_models" / "real_test" / f"{truth.model_id}.obj", class_id=truth.class_id,
                         expected_size_m=truth.size_m * 1.05)
        assert scan.warnings == ()
        np.testing.assert_allclose(scan.size_m, truth.size_m, rtol=1e-6)  # the scan is the truth's mesh
        start = _perturbed(truth.world_pose, yaw_deg=12.0, shift_m=np.array([0.008, 0.0, -0.006]))
        result = refine_object(rec.measured_points, world_pose=start, size_m=truth.size_m, class_id=truth.class_id,
                               model=scan, plane=rec.plane)
        assert _rotation_error(result.world_pose, truth.world_pose, truth.class_id) < 2.0, truth
        assert np.linalg.norm(result.world_pose[:3, 3] - truth.world_pose[:3, 3]) < 0.004, truth
        assert result.fitness > 0.7


def test_a_mug_scan_turned_half_round_is_turned_back(scene):
    root, rec, truths = scene
    mug = next(t for t in truths if t.class_id == MUG)
    scan = load_scan(root / "obj_models" / "real_test" / f"{mug.model_id}.obj", class_id=MUG)
    start = _perturbed(mug.world_pose, yaw_deg=180.0, shift_m=np.zeros(3))  # the handle on the wrong side
    result = refine_object(rec.measured_points, world_pose=start, size_m=mug.size_m, class_id=MUG, model=scan,
                           plane=rec.plane)
    assert rotation_angle_deg(result.world_pose[:3, :3], mug.world_pose[:3, :3]) < 2.0


def test_template_refinement_resizes_a_wrong_box(scene):
    _, rec, truths = scene
    can = next(t for t in truths if t.class_id == CAN)
    start_size = can.size_m * np.array([1.15, 0.9, 1.15])
    result = refine_object(rec.measured_points, world_pose=_perturbed(can.world_pose, yaw_deg=0.0,
                           shift_m=np.array([0.005, 0.0, 0.004])), size_m=start_size, class_id=CAN, plane=rec.plane)
    assert not result.model.is_scan
    np.testing.assert_allclose(result.size_m, can.size_m, rtol=0.05)
    assert np.linalg.norm(result.world_pose[:3, 3] - can.world_pose[:3, 3]) < 0.005
    assert _rotation_error(result.world_pose, can.world_pose, CAN) < 2.0


def test_template_is_the_class_shape_stretched_to_the_box():
    template = category_template(MUG, np.array([0.12, 0.09, 0.08]))
    vertices = template.metric_vertices()
    np.testing.assert_allclose(np.ptp(vertices, axis=0), [0.12, 0.09, 0.08], atol=1e-9)
    np.testing.assert_allclose((vertices.max(axis=0) + vertices.min(axis=0)) / 2, 0.0, atol=1e-9)
    assert template.shape.part_faces("handle").any()
    # the handle is on +x (the canonical mug convention)
    handle = template.shape.mesh.vertices[template.faces[template.shape.part_faces("handle")]]
    assert handle[..., 0].mean() > 0.2


def test_a_mug_template_keeps_its_body_round_and_its_handle_takes_the_rest_of_the_box():
    for size in ([0.12, 0.09, 0.08], [0.10, 0.11, 0.085], [0.15, 0.10, 0.08]):
        template = category_template(MUG, np.array(size))
        vertices = template.metric_vertices()
        np.testing.assert_allclose(np.ptp(vertices, axis=0), size, atol=1e-9)
        handle = np.zeros(len(vertices), dtype=bool)
        handle[template.faces[template.shape.part_faces("handle")].ravel()] = True
        body = vertices[~handle]
        # the body is round whatever the box: its diameter is the box's depth, on both axes
        np.testing.assert_allclose(np.ptp(body[:, 0]), size[2], rtol=1e-6)
        np.testing.assert_allclose(np.ptp(body[:, 2]), size[2], rtol=1e-6)
        # the body sits at -x, the handle reaches out to the box's +x face
        np.testing.assert_allclose(body[:, 0].min(), -size[0] / 2, atol=1e-9)
        np.testing.assert_allclose(vertices[handle, 0].max(), size[0] / 2, atol=1e-9)


def test_a_box_without_room_for_a_handle_stretches_the_mug_whole():
    template = category_template(MUG, np.array([0.08, 0.09, 0.09]))
    np.testing.assert_allclose(np.ptp(template.metric_vertices(), axis=0), [0.08, 0.09, 0.09], atol=1e-9)


@pytest.mark.slow
def test_template_refinement_finds_a_mugs_handle_reach(scene):
    _, rec, truths = scene
    mug = next(t for t in truths if t.class_id == MUG)
    # the template's handle-to-body ratio is not this mug's: start from a box a fifth too short along x
    start_size = mug.size_m * np.array([0.82, 1.0, 0.95])
    result = refine_object(rec.measured_points, world_pose=mug.world_pose, size_m=start_size, class_id=MUG,
                           plane=rec.plane)
    np.testing.assert_allclose(result.size_m, mug.size_m, rtol=0.08)
    assert np.linalg.norm(result.world_pose[:3, 3] - mug.world_pose[:3, 3]) < 0.006


def test_a_laptop_template_opens_its_lid_to_the_angle_asked():
    size = np.array([0.33, 0.24, 0.24])
    for angle, lid_leans_back in ((75.0, False), (130.0, True)):
        vertices = category_template(LAPTOP, size, lid_angle_deg=angle).metric_vertices()
        np.testing.assert_allclose(np.ptp(vertices, axis=0), size, atol=1e-9)
        top = vertices[vertices[:, 1] > vertices[:, 1].max() - 0.003]
        # a lid leaning back past the upright is the box's back (-z); one leaning forward stays inside
        assert (top[:, 2].min() < -size[2] / 2 + 0.01) == lid_leans_back, angle


def _write_mesh(path, vertices, faces):
    path.write_bytes(obj_bytes(vertices, faces))
    return path


@pytest.fixture()
def mug_scan(scene):
    root, _, truths = scene
    mug = next(t for t in truths if t.class_id == MUG)
    scan = load_scan(root / "obj_models" / "real_test" / f"{mug.model_id}.obj", class_id=MUG)
    return scan, mug


def test_a_scan_in_millimetres_is_rescaled_with_a_warning(tmp_path, mug_scan):
    scan, mug = mug_scan
    path = _write_mesh(tmp_path / "mug_mm.obj", 1000.0 * scan.metric_vertices(), scan.faces)
    loaded = load_scan(path, class_id=MUG, expected_size_m=mug.size_m * 0.95)
    np.testing.assert_allclose(loaded.size_m, mug.size_m, rtol=1e-6)
    assert len(loaded.warnings) == 1 and "mm" in loaded.warnings[0] and str(path) in loaded.warnings[0]
    # the handle faces are found on a scan without parts: the same as the template rule on the true mesh
    assert loaded.shape.part_faces("handle").sum() > 0


def test_a_scan_in_no_known_unit_is_refused_naming_the_file(tmp_path, mug_scan):
    scan, mug = mug_scan
    path = _write_mesh(tmp_path / "mug_wrong.obj", 37.0 * scan.metric_vertices(), scan.faces)
    with pytest.raises(DataError) as error:
        load_scan(path, class_id=MUG, expected_size_m=mug.size_m)
    assert str(path) in str(error.value) and "units" in str(error.value)


def test_an_off_centre_scan_is_recentred_and_an_unreadable_one_refused(tmp_path, mug_scan):
    scan, _ = mug_scan
    path = _write_mesh(tmp_path / "mug_off.obj", scan.metric_vertices() + [0.02, 0.0, 0.0], scan.faces)
    loaded = load_scan(path, class_id=MUG)
    np.testing.assert_allclose(loaded.metric_vertices(), scan.metric_vertices(), atol=1e-7)
    assert any("recentred" in w for w in loaded.warnings)
    bad = tmp_path / "broken.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(DataError, match="broken.obj"):
        load_scan(bad, class_id=MUG)
    with pytest.raises(DataError, match="not found"):
        load_scan(tmp_path / "missing.obj", class_id=MUG)
