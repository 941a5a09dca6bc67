"""``nocs-studio annotate``: reconstruct, add an object by a click with its scan, export; bad input keeps the work."""

from __future__ import annotations

import json

import numpy as np
import pytest

from annotate.sequence_eval import _interior_pixel, truth_objects
from annotate.session import AnnotationSession
from nocs_studio.categories import MUG
from nocs_studio.cli import main
from nocs_studio.geometry import rotation_angle_deg
from nocs_studio.io.dataset import open_nocs_dataset, open_nocs_sequence
from nocs_studio.synth.writer import obj_bytes


@pytest.fixture(scope="module")
def truth(tiny_sequence):
    sequence = open_nocs_sequence(tiny_sequence / "real" / "test" / "scene_1", gts_dir=tiny_sequence / "gts")
    frames = list(sequence)
    mug = next(t for t in truth_objects(frames, sequence.camera_to_world) if t.class_id == MUG)
    inst = next(i for i in frames[mug.best_frame].gt.objects() if i.instance_id == mug.instance_id)
    return sequence, mug, _interior_pixel(inst.mask)


@pytest.mark.slow
def test_click_refine_export_through_the_command_and_reopen(tmp_path, tiny_sequence, truth, capsys):
    sequence, mug, (u, v) = truth
    folder = tiny_sequence / "real" / "test" / "scene_1"
    scan = tiny_sequence / "obj_models" / "real_test" / f"{mug.model_id}.obj"
    project, out = tmp_path / "project", tmp_path / "export"
    code = main(["annotate", str(folder), "--project", str(project), "--click", str(mug.best_frame), str(u), str(v),
                 "mug", "--mesh", str(scan), "--export", str(out)])
    assert code == 0
    state = json.loads(capsys.readouterr().out)
    assert state["pose_source"] == "sequence" and len(state["objects"]) == 1
    assert state["objects"][0]["name"] == mug.model_id and state["objects"][0]["status"] == "refined"
    # the exported pose of the mug in its best frame is the truth's
    exported = open_nocs_dataset(out, gts_dir=out / "gts")
    pose = exported[mug.best_frame].gt.instances[0].pose
    truth_pose = np.linalg.inv(sequence.camera_to_world[mug.best_frame]) @ mug.world_pose
    assert rotation_angle_deg(pose.rotation, truth_pose[:3, :3]) < 2.0
    assert np.linalg.norm(pose.translation - truth_pose[:3, 3]) < 0.005
    # reopening reuses the saved trajectory and keeps the object
    with AnnotationSession.open(folder, project_dir=project) as session:
        assert len(session.store.labels.objects) == 1
        np.testing.assert_allclose(session.reconstruction.camera_to_world, sequence.camera_to_world, atol=1e-12)


@pytest.mark.slow
def test_a_mesh_in_wrong_units_is_one_clear_error_and_the_project_keeps_its_objects(tmp_path, tiny_sequence, truth,
                                                                                    capsys):
    _, mug, (u, v) = truth
    folder = tiny_sequence / "real" / "test" / "scene_1"
    project = tmp_path / "project"
    assert main(["annotate", str(folder), "--project", str(project), "--click", str(mug.best_frame), str(u), str(v),
                 "6"]) == 0  # the template
    capsys.readouterr()
    from annotate.object_model import load_scan

    scan = load_scan(tiny_sequence / "obj_models" / "real_test" / f"{mug.model_id}.obj", class_id=MUG)
    wrong = tmp_path / "mug_inches.obj"
    wrong.write_bytes(obj_bytes(scan.metric_vertices() * 39.37, scan.faces))
    code = main(["annotate", str(folder), "--project", str(project), "--click", str(mug.best_frame), str(u), str(v),
                 "mug", "--mesh", str(wrong)])
    error = capsys.readouterr().err
    last = error.strip().splitlines()[-1]  # after the progress bar
    assert code == 2 and "Traceback" not in error and str(wrong) in last and "units" in last
    with AnnotationSession.open(folder, project_dir=project) as session:
        labels = session.store.labels
        assert [o.class_id for o in labels.objects.values()] == [MUG]


def test_bad_arguments_exit_2_without_traceback(tmp_path, tiny_sequence, capsys):
    folder = tiny_sequence / "real" / "test" / "scene_1"
    assert main(["annotate", str(folder), "--project", str(tmp_path / "p"), "--click", "0", "1", "1", "spoon"]) == 2
    assert "class name" in capsys.readouterr().err
    assert main(["annotate", str(tmp_path / "nowhere"), "--project", str(tmp_path / "p")]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["annotate", str(folder), "--project", str(tmp_path / "p"), "--export", str(tmp_path / "e")]) == 2
    assert "no objects to export" in capsys.readouterr().err
