"""Mesh importer: per-source canonicalisation to NOCS, the public obj_models layout, bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from nocs_studio.categories import CLASS_IDS
from nocs_studio.errors import DataError
from nocs_studio.geometry import CAMERA_INTRINSICS, ObjectPose, backproject, fit_similarity, rotation_angle_deg, rotation_from_axis_angle
from nocs_studio.synth.shapes import DIAGONAL_RANGES_M
from nocs_studio.synth.shapes.importer import import_mesh, import_mesh_folder

SIZE = np.array([0.1, 0.2, 0.3])


def _marked_box(size=SIZE) -> trimesh.Trimesh:
    """A box with a small spike on its +z face (shows where +z went) and one on +y."""
    box = trimesh.creation.box(extents=size)
    spike_z = trimesh.creation.cone(radius=0.01, height=0.05)  # along +z from its base
    spike_z.apply_translation([0.0, 0.0, size[2] / 2])
    return trimesh.util.concatenate([box, spike_z])


def _signed_volume(shape) -> float:
    v = shape.mesh.vertices[shape.mesh.faces]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def test_z_up_metres_become_y_up_with_the_metric_scale(tmp_path):
    path = tmp_path / "scan.ply"
    _marked_box().export(path)
    shape = import_mesh(path, class_id=CLASS_IDS["can"], source="z-up-m")
    full = np.array([0.1, 0.2, 0.3 + 0.05])  # the spike adds 5 cm along the file's z
    np.testing.assert_allclose(shape.scale_m, np.linalg.norm(full), rtol=1e-6)  # PLY stores float32
    # file (x, y, z) -> NOCS (x, z, -y): the file's z extent is now the height
    np.testing.assert_allclose(shape.extents, full[[0, 2, 1]] / np.linalg.norm(full), rtol=1e-6)
    np.testing.assert_allclose(shape.nocs_vertices.min(axis=0) + shape.nocs_vertices.max(axis=0), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(np.ptp(shape.mesh.vertices, axis=0)), 1.0, rtol=1e-12)
    assert shape.mesh.vertices[:, 1].argmax() in np.flatnonzero(np.isclose(shape.mesh.vertices[:, 0], 0) & np.isclose(shape.mesh.vertices[:, 2], 0))  # the spike tip is on top
    assert _signed_volume(shape) > 0 and shape.name == "scan" and shape.split in ("train", "val", "test")


def test_public_obj_models_layout(tmp_path):
    root = tmp_path / "obj_models"
    mug = root / "train" / "03797390" / "1a2b3c" / "model.obj"
    mug.parent.mkdir(parents=True)
    _marked_box(SIZE / np.linalg.norm(SIZE)).export(mug)  # ShapeNet: normalised size, no unit
    real = root / "real_test" / "bottle_red_stanford_norm.obj"
    real.parent.mkdir(parents=True)
    trimesh.creation.cylinder(radius=0.035, height=0.2).export(real)
    shapes = import_mesh_folder(root)
    by_name = {s.name: s for s in shapes}
    assert sorted(by_name) == ["1a2b3c", "bottle_red_stanford_norm"]
    mug_shape, bottle = by_name["1a2b3c"], by_name["bottle_red_stanford_norm"]
    assert mug_shape.class_id == CLASS_IDS["mug"] and bottle.class_id == CLASS_IDS["bottle"]
    # CAMERA meshes are z-flipped relative to the renderer: the +z spike points to -z, faces re-wound
    assert np.median(mug_shape.mesh.vertices[:, 2]) < -0.3  # the spike's many vertices are at -z now
    assert _signed_volume(mug_shape) > 0
    low, high = DIAGONAL_RANGES_M[CLASS_IDS["mug"]]
    assert low <= mug_shape.scale_m <= high  # no metric size in ShapeNet: the category's range
    assert {s.name: s.scale_m for s in import_mesh_folder(root)}["1a2b3c"] == mug_shape.scale_m  # fixed per model
    # real models are metric and canonical: the cylinder (z axis in trimesh) stays as it is
    np.testing.assert_allclose(bottle.scale_m, np.linalg.norm([0.07, 0.07, 0.2]), rtol=1e-3)
    assert bottle.extents[2] > bottle.extents[1]


def test_class_from_folder_names_and_units(tmp_path):
    (tmp_path / "bowl").mkdir()
    trimesh.creation.icosphere(subdivisions=1, radius=80.0).export(tmp_path / "bowl" / "my bowl.obj")  # millimetres
    (shape,) = import_mesh_folder(tmp_path, unit_m=0.001)
    assert shape.class_id == CLASS_IDS["bowl"] and shape.name == "my_bowl"  # names without whitespace
    np.testing.assert_allclose(shape.scale_m, np.linalg.norm(np.ptp(trimesh.creation.icosphere(subdivisions=1, radius=0.08).vertices, axis=0)), rtol=1e-9)
    (tmp_path / "misc").mkdir()
    trimesh.creation.box().export(tmp_path / "misc" / "thing.obj")
    with pytest.raises(DataError, match="cannot tell the class"):
        import_mesh_folder(tmp_path)
    assert {s.class_id for s in import_mesh_folder(tmp_path, class_id=0)} == {0}


@pytest.mark.parametrize("name, content, problem", [
    ("empty.obj", b"", "empty file"),
    ("words.obj", b"this is not a mesh at all\n", "no triangles|not a readable mesh"),
    ("cloud.ply", trimesh.PointCloud(np.random.default_rng(0).random((20, 3))).export(file_type="ply"), "no triangles|not a readable mesh"),
    ("broken.glb", b"glTF\x02\x00\x00\x00garbage", "not a readable mesh"),
    ("flat.obj", b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "degenerate"),
])
def test_bad_mesh_files_give_one_line_errors_and_stay_untouched(tmp_path, name, content, problem):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(DataError, match=problem) as info:
        import_mesh(path, class_id=1)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
    assert path.read_bytes() == content


def test_missing_or_empty_folder(tmp_path):
    with pytest.raises(DataError, match="not found"):
        import_mesh_folder(tmp_path / "nope")
    with pytest.raises(DataError, match="no meshes"):
        import_mesh_folder(tmp_path)


def test_an_imported_mesh_renders_with_exact_nocs(tmp_path):
    from nocs_studio.synth.materials import plain_material
    from nocs_studio.synth.render import SceneObject, render
    from nocs_studio.synth.shading import Light, Lighting

    path = tmp_path / "camera" / "cam.glb"
    path.parent.mkdir()
    _marked_box().export(path)
    (shape,) = import_mesh_folder(tmp_path)
    intrinsics = CAMERA_INTRINSICS.scaled(0.25)
    pose = ObjectPose(shape.class_id, rotation_from_axis_angle([1, 2, 0.5], 0.7), [0.02, -0.01, 0.6], shape.scale_m, shape.extents)
    lighting = Lighting((Light(np.zeros(3), np.ones(3)),), np.full(3, 0.2), np.array([0.0, -1.0, 0.0]))
    rendering = render([SceneObject(shape, pose, plain_material(shape), 1)], intrinsics, lighting=lighting)
    points, (rows, cols) = backproject(rendering.depth_m, intrinsics, rendering.instance_ids == 1)
    assert len(points) > 200
    fit = fit_similarity(rendering.nocs[rows, cols], points, rng=0)
    assert float(rotation_angle_deg(fit.rotation, pose.rotation)) < 0.05
    assert np.linalg.norm(fit.translation - pose.translation) < 1e-4 and abs(fit.scale / pose.scale - 1) < 1e-4


def _library(root: Path) -> Path:
    (root / "mug").mkdir(parents=True)
    (root / "bottle").mkdir()
    cup = trimesh.util.concatenate([trimesh.creation.cylinder(radius=0.04, height=0.1),
                                    trimesh.creation.box(extents=[0.04, 0.05, 0.01]).apply_translation([0.055, 0, 0])])
    cup.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # cylinder axis z -> y
    cup.export(root / "mug" / "my_mug.obj")
    bottle = trimesh.creation.cylinder(radius=0.035, height=0.25)
    bottle.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    bottle.export(root / "bottle" / "my_bottle.ply")
    return root


def test_generate_draws_the_imported_classes_from_the_meshes(tmp_path):
    from nocs_studio.io.dataset import open_nocs_dataset
    from nocs_studio.synth.consistency import check_consistency
    from nocs_studio.synth.generate import generate_dataset

    library = _library(tmp_path / "meshes")
    out = tmp_path / "out"
    generate_dataset(out, split="val", count=3, seed=2, scale=0.25, meshes=library, progress=False)
    dataset = open_nocs_dataset(out / "camera" / "val", gts_dir=out / "gts")
    models = {(line.class_id, line.model_id) for i in range(len(dataset)) for line in dataset.meta(i)}
    assert {m for _, m in models if m.startswith("my_")}  # the imported meshes do appear
    for class_id, model_id in models:
        if class_id == CLASS_IDS["mug"]:
            assert model_id.startswith("my_mug_")
        if class_id == CLASS_IDS["bottle"]:
            assert model_id.startswith("my_bottle_")
        if class_id in (CLASS_IDS["bowl"], CLASS_IDS["laptop"]):
            assert model_id.startswith(("bowl_", "laptop_"))  # classes without meshes stay procedural
    summary = check_consistency(out / "camera" / "val", out / "gts").summary()
    assert summary["rotation_deg"]["median"] < 1.0 and summary["translation_mm"]["median"] < 5.0


def test_generate_with_a_bad_mesh_writes_nothing(tmp_path):
    from nocs_studio.cli import main

    library = _library(tmp_path / "meshes")
    (library / "mug" / "broken.obj").write_bytes(b"")
    assert main(["generate", str(tmp_path / "out"), "--count", "1", "--scale", "0.25", "--meshes", str(library)]) == 2
    assert not (tmp_path / "out").exists()
    (library / "mug" / "broken.obj").unlink()
    trimesh.creation.box(extents=[100.0, 80.0, 90.0]).export(library / "mug" / "millimetres.obj")
    with pytest.raises(DataError, match="m across"):
        from nocs_studio.synth.generate import generate_dataset

        generate_dataset(tmp_path / "out", split="val", count=1, scale=0.25, meshes=library, progress=False)
    assert not (tmp_path / "out").exists()


def test_an_imported_mug_knows_its_handle(tmp_path):
    (shape,) = import_mesh_folder(_library(tmp_path / "meshes") / "mug")
    assert shape.part_names == ("body", "handle")
    centres = shape.mesh.vertices[shape.mesh.faces].mean(axis=1)
    handle = shape.part_faces("handle")
    assert handle.sum() == 10  # the box stuck on at +x: 12 triangles, 2 of them inside the cup
    rim = (0.04 - 0.0175) / np.linalg.norm([0.115, 0.1, 0.08])  # the cup wall at +x in NOCS - 0.5 units
    assert (centres[handle, 0] > rim).all() and (centres[~handle, 0] <= rim + 1e-9).all()


def test_sequences_film_the_imported_meshes_too(tmp_path):
    from nocs_studio.io.dataset import open_nocs_sequence
    from nocs_studio.synth.sequence import SequenceSettings, generate_sequences, scene_folder

    library = _library(tmp_path / "meshes")
    generate_sequences(tmp_path / "out", split="test", seed=3, settings=SequenceSettings(frames=2, num_objects=6, scale=0.2, meshes=str(library)), progress=False)
    frame = open_nocs_sequence(scene_folder(tmp_path / "out", "test", 1), gts_dir=tmp_path / "out" / "gts")[0]
    names = {inst.class_id: inst.model_id for inst in frame.gt.instances}
    assert names[CLASS_IDS["mug"]].startswith("my_mug_") and names[CLASS_IDS["bottle"]].startswith("my_bottle_")
    assert (tmp_path / "out" / "obj_models" / "real_test" / f"{names[CLASS_IDS['mug']]}.obj").is_file()
