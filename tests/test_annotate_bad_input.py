"""Bad input through the engine and ``nocs-studio annotate``: the tool keeps working and nothing saved is lost.

- a sequence whose depth PNG is missing for some frames: reconstructed from the others, the labels
  still render into every frame, the export keeps them with empty depth, the review flags them;
- a scan in millimetres or centimetres: detected from the clicked box and rescaled;
- a corrupt project: a garbage snapshot is rebuilt from the journal; a journal damaged in the
  middle (with no snapshot to start after it) is one clear error naming the file, exit 2, and
  nothing is deleted or rewritten.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from annotate.sequence_eval import _interior_pixel, truth_objects
from annotate.session import AnnotationSession
from annotate.store import JOURNAL_FILE, SNAPSHOT_FILE
from nocs_studio.categories import MUG
from nocs_studio.cli import main
from nocs_studio.io.dataset import open_nocs_dataset, open_nocs_sequence
from nocs_studio.synth.writer import obj_bytes

MISSING = (2, 5)


@pytest.fixture(scope="module")
def truth(tiny_sequence):
    sequence = open_nocs_sequence(tiny_sequence / "real" / "test" / "scene_1", gts_dir=tiny_sequence / "gts")
    frames = list(sequence)
    return sequence, frames, truth_objects(frames, sequence.camera_to_world)


def _add_truth(session, truths, scans):
    for t in truths:
        session.store.add_object(class_id=t.class_id, world_pose=t.world_pose, size_m=t.size_m,
                                 instance_name=t.model_id, mesh_path=str(scans / f"{t.model_id}.obj"))


def _last_line(text: str) -> str:
    return text.strip().splitlines()[-1]


@pytest.mark.parametrize("track", [False, True], ids=["sequence-poses", "tracked"])
def test_missing_depth_pngs_skip_those_frames_and_the_rest_still_works(tmp_path, tiny_sequence, truth, capsys, track):
    sequence, frames, truths = truth
    folder = tmp_path / "real" / "test" / "scene_1"
    shutil.copytree(tiny_sequence / "real" / "test" / "scene_1", folder)
    for index in MISSING:
        (folder / f"{index:04d}_depth.png").unlink()
    project, out = tmp_path / "project", tmp_path / "export"
    with AnnotationSession.open(folder, project_dir=project, track=track) as session:
        assert session.frames_without_depth == MISSING
        untracked = set(np.flatnonzero(~session.reconstruction.quality.tracked).tolist())
        # tracked: they keep a predicted pose (this 8-frame sequence's 15 cm steps lose later frames too)
        assert untracked >= set(MISSING) if track else untracked == set()
        _add_truth(session, truths, tiny_sequence / "obj_models" / "real_test")
    args = ["annotate", str(folder), "--project", str(project), "--review", "--export", str(out)]
    if track:
        args.append("--track")  # the saved trajectory is reused: the flag no longer changes anything
    assert main(args) == 0
    captured = capsys.readouterr()
    state = json.loads(captured.out)
    assert state["frames_without_depth"] == list(MISSING)
    for index in MISSING:
        assert f"frame {index} has no depth" in captured.err and f"{index:04d}_depth.png" in captured.err
        assert any(w.startswith(f"frame {index} ") and "valid depth" in w for w in state["warnings"])
    assert "reviewed 8 frames" in captured.err
    with AnnotationSession.open(folder, project_dir=project) as session:
        flags = session.store.labels.frames
        assert all("missing_depth" in flags[session.sequence.frame_ids[i]]["flags"] for i in MISSING)
        if track:
            assert all("untracked" in flags[session.sequence.frame_ids[i]]["flags"] for i in MISSING)
    # every frame is exported, numbered as in the sequence; the ones without depth with empty depth
    exported = open_nocs_dataset(out)
    assert len(exported) == len(sequence)
    for index in range(len(sequence)):
        frame = exported[index]
        if index in MISSING:
            assert not frame.depth_m.any()
        else:
            np.testing.assert_allclose(frame.depth_m, frames[index].depth_m, atol=6e-4)
        if "untracked" in flags.get(session.sequence.frame_ids[index], {}).get("flags", ()):
            continue  # its labels follow a predicted pose (flagged above for review), not a measured one
        shown = [t for t in truths if any(i.instance_id == t.instance_id and i.mask.sum() > 30
                                          for i in frames[index].gt.objects())]
        assert sum(inst.mask.any() for inst in frame.gt.instances) >= len(shown) - 1
    if not track:  # with the sequence's poses the labels in a frame without depth are the truth's
        for index in MISSING:
            for inst in frames[index].gt.objects():
                if inst.mask.sum() < 30:
                    continue
                mine = next(i for i in exported[index].gt.instances if i.model_id == inst.model_id)
                assert np.count_nonzero(mine.mask & inst.mask) / np.count_nonzero(mine.mask | inst.mask) > 0.9


@pytest.mark.parametrize("unit, factor", [("mm", 1000.0), ("cm", 100.0)])
def test_a_scan_in_mm_or_cm_is_detected_and_rescaled(tmp_path, tiny_sequence, truth, capsys, unit, factor):
    from annotate.object_model import load_scan

    sequence, frames, truths = truth
    mug = next(t for t in truths if t.class_id == MUG)
    inst = next(i for i in frames[mug.best_frame].gt.objects() if i.instance_id == mug.instance_id)
    u, v = _interior_pixel(inst.mask)
    scan = load_scan(tiny_sequence / "obj_models" / "real_test" / f"{mug.model_id}.obj", class_id=MUG)
    scaled = tmp_path / f"mug_{unit}.obj"
    scaled.write_bytes(obj_bytes(scan.metric_vertices() * factor, scan.faces))
    folder = tiny_sequence / "real" / "test" / "scene_1"
    code = main(["annotate", str(folder), "--project", str(tmp_path / "project"), "--click", str(mug.best_frame),
                 str(u), str(v), "mug", "--mesh", str(scaled)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert f"mesh is in {unit}" in captured.err and str(scaled) in captured.err
    state = json.loads(captured.out)
    (obj,) = state["objects"]
    np.testing.assert_allclose(obj["size_m"], mug.size_m, atol=2e-4)  # the scan's true size, not 100x / 1000x
    assert np.linalg.norm(np.array(obj["position_m"]) - mug.world_pose[:3, 3]) < 0.005


def _project_with_objects(tmp_path, tiny_sequence, truths):
    folder = tiny_sequence / "real" / "test" / "scene_1"
    project = tmp_path / "project"
    with AnnotationSession.open(folder, project_dir=project) as session:
        _add_truth(session, truths, tiny_sequence / "obj_models" / "real_test")
        session.store.update_object("obj-1", status="reviewed")
    return folder, project


def test_a_garbage_snapshot_is_rebuilt_from_the_journal(tmp_path, tiny_sequence, truth, capsys):
    _, _, truths = truth
    folder, project = _project_with_objects(tmp_path, tiny_sequence, truths)
    (project / SNAPSHOT_FILE).write_bytes(b"\x00garbage{not json")
    assert main(["annotate", str(folder), "--project", str(project)]) == 0
    captured = capsys.readouterr()
    assert "rebuilt from the journal" in captured.err and "Traceback" not in captured.err
    state = json.loads(captured.out)
    assert [o["name"] for o in state["objects"]] == [t.model_id for t in truths]
    assert state["objects"][0]["status"] == "reviewed"
    json.loads((project / SNAPSHOT_FILE).read_text())  # a good snapshot again


def test_a_journal_damaged_in_the_middle_is_one_clear_error_and_nothing_is_deleted(tmp_path, tiny_sequence, truth,
                                                                                   capsys):
    _, _, truths = truth
    folder, project = _project_with_objects(tmp_path, tiny_sequence, truths)
    journal = project / JOURNAL_FILE
    lines = journal.read_bytes().splitlines(keepends=True)
    assert len(lines) >= 4
    lines[2] = b'{"seq": 3, "op": garbage}\n'
    journal.write_bytes(b"".join(lines))
    (project / SNAPSHOT_FILE).unlink()  # no snapshot after the damage: the journal must be replayed
    files_before = {p.name: p.read_bytes() for p in project.iterdir() if p.is_file()}
    code = main(["annotate", str(folder), "--project", str(project)])
    error = capsys.readouterr().err
    assert code == 2 and "Traceback" not in error
    assert str(journal) in _last_line(error) and "damaged" in _last_line(error)
    files_after = {p.name: p.read_bytes() for p in project.iterdir() if p.is_file()}
    assert files_after == files_before  # nothing deleted, nothing rewritten


def test_a_garbage_trajectory_file_is_one_clear_error(tmp_path, tiny_sequence, truth, capsys):
    _, _, truths = truth
    folder, project = _project_with_objects(tmp_path, tiny_sequence, truths)
    (project / "trajectory.json").write_text("[1, 2")
    journal = (project / JOURNAL_FILE).read_bytes()
    assert main(["annotate", str(folder), "--project", str(project)]) == 2
    error = capsys.readouterr().err
    assert "trajectory.json" in _last_line(error) and "Traceback" not in error
    assert (project / JOURNAL_FILE).read_bytes() == journal
