"""Procedural shapes: NOCS canonical frame per category, sizes, watertightness, splits, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from nocs_studio.categories import BOTTLE, BOWL, CAMERA, CAN, LAPTOP, MUG, OBJECT_CLASS_IDS
from nocs_studio.synth.shapes import DIAGONAL_RANGES_M, DISTRACTOR_KINDS, instance_ids, make_shape, nth_instance_id, split_of
from nocs_studio.synth.shapes.bottle import HEIGHT_RANGE_M as BOTTLE_HEIGHTS
from nocs_studio.synth.shapes.bowl import DIAMETER_RANGE_M as BOWL_DIAMETERS
from nocs_studio.synth.shapes.can import HEIGHT_RANGE_M as CAN_HEIGHTS
from nocs_studio.synth.shapes.laptop import build_laptop
from nocs_studio.synth.shapes.mug import HEIGHT_RANGE_M as MUG_HEIGHTS

ALL_CLASSES = (0, *OBJECT_CLASS_IDS)
IDS = (0, 3, 8, 9, 17)


def _part_vertices(shape, name):
    faces = shape.mesh.faces[shape.part_faces(name)]
    assert len(faces), f"{shape.name} has no part {name}"
    return np.asarray(shape.mesh.vertices)[np.unique(faces)]


def _axis_xz(shape, part="body"):
    v = _part_vertices(shape, part)
    return (v[:, [0, 2]].min(axis=0) + v[:, [0, 2]].max(axis=0)) / 2.0


@pytest.mark.parametrize("class_id", ALL_CLASSES)
def test_unit_diagonal_centred_and_nocs_in_unit_cube(class_id):
    for instance_id in IDS:
        shape = make_shape(class_id, instance_id)
        v = np.asarray(shape.mesh.vertices)
        lo, hi = v.min(axis=0), v.max(axis=0)
        assert abs(np.linalg.norm(hi - lo) - 1.0) < 1e-6
        np.testing.assert_allclose((lo + hi) / 2.0, 0.0, atol=1e-9)
        np.testing.assert_allclose(shape.extents, hi - lo, atol=1e-9)
        np.testing.assert_array_equal(shape.nocs_vertices, v + 0.5)
        assert shape.nocs_vertices.min() >= 0.0 and shape.nocs_vertices.max() <= 1.0
        np.testing.assert_allclose(shape.metric_vertices().max(axis=0) - shape.metric_vertices().min(axis=0), shape.scale_m * shape.extents)


@pytest.mark.parametrize("class_id", ALL_CLASSES)
def test_closed_outward_meshes_and_sizes_in_range(class_id):
    lo_m, hi_m = DIAGONAL_RANGES_M[class_id]
    for instance_id in range(12):
        shape = make_shape(class_id, instance_id)
        assert shape.mesh.is_watertight, shape.model_id
        for component in shape.mesh.split(only_watertight=False):
            assert component.is_volume and component.volume > 0, shape.model_id  # outward normals
        assert lo_m <= shape.scale_m <= hi_m, (shape.model_id, shape.scale_m)


@pytest.mark.parametrize(("class_id", "heights"), [(BOTTLE, BOTTLE_HEIGHTS), (CAN, CAN_HEIGHTS), (MUG, MUG_HEIGHTS)])
def test_metric_heights_in_range(class_id, heights):
    for instance_id in range(12):
        shape = make_shape(class_id, instance_id)
        height = shape.scale_m * shape.extents[1]
        assert heights[0] - 0.005 <= height <= heights[1] + 0.005, (shape.model_id, height)


def test_bowl_diameters_in_range():
    for instance_id in range(12):
        shape = make_shape(BOWL, instance_id)
        diameter = shape.scale_m * shape.extents[0]
        assert BOWL_DIAMETERS[0] <= diameter <= BOWL_DIAMETERS[1] + 0.01


@pytest.mark.parametrize("class_id", [BOTTLE, BOWL, CAN])
def test_symmetric_classes_are_round_about_y(class_id):
    for instance_id in IDS:
        shape = make_shape(class_id, instance_id)
        v = np.asarray(shape.mesh.vertices)
        radius = np.hypot(v[:, 0], v[:, 2])
        assert abs(shape.extents[0] - shape.extents[2]) < 1e-3
        assert radius.max() <= shape.extents[0] / 2 + 1e-9  # the axis of revolution is the y axis


def test_bottle_cap_on_top():
    for instance_id in IDS:
        shape = make_shape(BOTTLE, instance_id)
        cap = _part_vertices(shape, "cap")
        assert cap[:, 1].max() == pytest.approx(shape.extents[1] / 2)
        assert cap[:, 1].min() > 0.25 * shape.extents[1]  # the cap is in the top quarter
        body = _part_vertices(shape, "body")
        assert body[:, 1].min() == pytest.approx(-shape.extents[1] / 2)


@pytest.mark.parametrize("class_id", [BOWL, MUG])
def test_open_vessels_open_upwards(class_id):
    """Near the axis the only surfaces are the bottom and the cavity floor: the rim is at +y."""
    for instance_id in IDS:
        shape = make_shape(class_id, instance_id)
        v = _part_vertices(shape, "body")
        near_axis = np.hypot(*(v[:, [0, 2]] - _axis_xz(shape)).T) < 0.03
        assert near_axis.sum() >= 2
        depth = shape.extents[1] / 2 - v[near_axis, 1].max()  # rim height minus cavity floor
        assert depth > 0.4 * shape.extents[1]
        assert v[:, 1].max() == pytest.approx(shape.extents[1] / 2)


def test_mug_handle_towards_plus_x():
    for instance_id in IDS:
        shape = make_shape(MUG, instance_id)
        handle = _part_vertices(shape, "handle")
        axis_x = _axis_xz(shape)[0]
        assert handle[:, 0].min() > axis_x  # entirely on the +x side of the body's axis
        assert handle[:, 0].max() == pytest.approx(shape.extents[0] / 2)  # the +x extreme is the handle
        assert abs(handle[:, 2].mean()) < 1e-6  # in the x-y plane through the axis
        assert abs(_axis_xz(shape)[1]) < 1e-9


def test_laptop_hinge_back_keyboard_front():
    for instance_id in IDS:
        shape = make_shape(LAPTOP, instance_id)
        hinge_z = _part_vertices(shape, "hinge")[:, 2].mean()
        keyboard_z = _part_vertices(shape, "keyboard")[:, 2].mean()
        touchpad_z = _part_vertices(shape, "touchpad")[:, 2].mean()
        base = _part_vertices(shape, "base")
        assert base[:, 2].min() <= hinge_z < keyboard_z < touchpad_z  # hinge at -z, front edge at +z
        assert touchpad_z < base[:, 2].max()
        assert base[:, 1].min() == pytest.approx(-shape.extents[1] / 2)  # stands on its base
        assert _part_vertices(shape, "lid")[:, 1].max() == pytest.approx(shape.extents[1] / 2)
        hinge = _part_vertices(shape, "hinge")
        assert np.ptp(hinge[:, 0]) > 5 * np.ptp(hinge[:, 2])  # the hinge runs along x


@pytest.mark.parametrize("angle_deg", [70.0, 90.0, 140.0])
def test_laptop_lid_opens_to_the_hinge_angle(angle_deg):
    parts = build_laptop(np.random.default_rng(5), hinge_angle_deg=angle_deg)
    lid = next(p for p in parts if p.face_names[0] == "lid").vertices
    # the lid is a box (width along x, length along u, thickness): u is its middle principal axis
    _, axes = np.linalg.eigh(np.cov((lid - lid.mean(axis=0)).T))
    u = axes[:, 1] * np.sign(axes[1, 1])
    assert abs(u[0]) < 1e-9
    assert np.degrees(np.arctan2(u[1], u[2])) == pytest.approx(angle_deg, abs=1e-6)  # from the base's +z


def test_camera_lens_towards_plus_z():
    for instance_id in range(10):
        shape = make_shape(CAMERA, instance_id)
        faces = shape.part_faces("glass")
        normals = shape.mesh.face_normals[faces]
        areas = shape.mesh.area_faces[faces]
        mean_normal = (normals * areas[:, None]).sum(axis=0)
        mean_normal /= np.linalg.norm(mean_normal)
        assert mean_normal[2] > 0.99, shape.model_id  # the glass faces forwards: +z
        body = _part_vertices(shape, "body")
        lens = _part_vertices(shape, "lens")
        assert lens[:, 2].max() > body[:, 2].max()
        assert body[:, 1].min() == pytest.approx(-shape.extents[1] / 2)  # stands on its base
        assert lens[:, 1].min() > body[:, 1].min()


def test_splits_are_disjoint_and_deterministic():
    ids = {split: set(instance_ids(split, 40)) for split in ("train", "val", "test")}
    assert ids["train"].isdisjoint(ids["val"]) and ids["train"].isdisjoint(ids["test"]) and ids["val"].isdisjoint(ids["test"])
    assert all(len(v) == 40 for v in ids.values())
    for split, members in ids.items():
        assert all(split_of(i) == split for i in members)
        assert all(make_shape(BOTTLE, i).split == split for i in list(members)[:3])
    assert instance_ids("val", 3, start=20) == [28, 38, 48]
    assert instance_ids("train", 3, start=6) == [6, 7, 10]
    for split in ("train", "val", "test"):
        assert [nth_instance_id(split, n) for n in range(25)] == instance_ids(split, 25)
    with pytest.raises(ValueError):
        instance_ids("holdout", 1)


@pytest.mark.parametrize("class_id", ALL_CLASSES)
def test_same_id_identical_vertices_different_ids_differ(class_id):
    build = make_shape.__wrapped__  # bypass the cache: really rebuild
    a, b = build(class_id, 7), build(class_id, 7)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    assert a.scale_m == b.scale_m
    extents = np.array([build(class_id, i).extents for i in range(6)])
    scales = np.array([build(class_id, i).scale_m for i in range(6)])
    assert np.ptp(scales) > 0.01 or np.ptp(extents, axis=0).max() > 0.02  # real intra-class variety


def test_distractor_kinds_all_occur():
    kinds = {make_shape(0, i).name for i in range(60)}
    assert kinds == set(DISTRACTOR_KINDS)
    assert all(make_shape(0, i).class_id == 0 for i in range(5))


def test_lathe_names_each_profile_segments_band_of_faces():
    import trimesh

    from nocs_studio.synth.shapes.parts import lathe

    # a stepped profile: bottom cap, wall, shoulder, top cap; each segment names its faces
    profile = np.array([[0.0, 0.0], [0.05, 0.0], [0.05, 0.10], [0.03, 0.14], [0.0, 0.14]])
    names = ["bottom", "wall", "shoulder", "top"]
    part = lathe(profile, names, sections=12)
    mesh = trimesh.Trimesh(part.vertices, part.faces, process=True)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert len(part.faces) == 12 * (2 + 2 * (len(profile) - 3))
    heights = part.vertices[part.faces][:, :, 1]
    for name, (y0, y1) in zip(names, [(0.0, 0.0), (0.0, 0.10), (0.10, 0.14), (0.14, 0.14)]):
        faces = part.face_names == name
        assert faces.sum() == (12 if name in ("bottom", "top") else 24)
        assert np.allclose(heights[faces].min(), y0) and np.allclose(heights[faces].max(), y1)


def test_crease_normals_smooth_a_cylinder_and_keep_its_rims_and_a_box_sharp():
    import trimesh

    from nocs_studio.synth.shapes.normals import crease_normals

    box = trimesh.creation.box(extents=[1.0, 2.0, 3.0])
    np.testing.assert_allclose(crease_normals(box.vertices, box.faces), np.repeat(box.face_normals[:, None, :], 3, axis=1), atol=1e-12)

    cylinder = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=32)
    normals = crease_normals(cylinder.vertices, cylinder.faces)
    corners = cylinder.vertices[cylinder.faces]  # (F, 3, 3)
    cap = np.abs(cylinder.face_normals[:, 2]) > 0.99
    np.testing.assert_allclose(normals[cap], np.repeat(cylinder.face_normals[cap][:, None, :], 3, axis=1), atol=1e-12)  # a 90 deg rim stays sharp
    radial = corners[~cap].copy()
    radial[..., 2] = 0.0
    radial /= np.linalg.norm(radial, axis=-1, keepdims=True)
    # the side is smooth: each corner's normal is (nearly) the radial direction at its vertex,
    # not the flat face's (11.25 deg off at a face's edge for 32 sections)
    assert (np.einsum("fkc,fkc->fk", normals[~cap], radial) > np.cos(np.radians(3.0))).all()
    assert (np.einsum("fc,fkc->fk", cylinder.face_normals[~cap], radial) < np.cos(np.radians(5.0))).all()
