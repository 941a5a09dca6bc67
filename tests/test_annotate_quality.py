"""Review: correct labels raise no flag, a label 2 cm off and a frame without depth are flagged, humans' states stay."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from annotate.quality import REVIEW_FLAGS, measure_frames, review_frames
from annotate.sequence_eval import truth_objects
from annotate.session import AnnotationSession
from nocs_studio.io.nocs_files import write_depth


def _labelled_session(folder, project, gts, scans):
    """A session whose objects are the generated sequence's true objects, with their scans."""
    session = AnnotationSession.open(folder, project_dir=project, gts_dir=gts)
    frames = list(session.sequence)
    for truth in truth_objects(frames, session.sequence.camera_to_world):
        session.store.add_object(class_id=truth.class_id, world_pose=truth.world_pose, size_m=truth.size_m,
                                 instance_name=truth.model_id, mesh_path=str(scans / f"{truth.model_id}.obj"),
                                 handle_visible=truth.handle_visible)
    return session


@pytest.fixture
def session(tiny_sequence, tmp_path):
    with _labelled_session(tiny_sequence / "real" / "test" / "scene_1", tmp_path / "project", tiny_sequence / "gts",
                           tiny_sequence / "obj_models" / "real_test") as opened:
        yield opened


def test_correct_labels_raise_no_flag_and_write_nothing(session):
    version = session.store.version
    report = review_frames(session)
    assert len(report.frames) == len(session.sequence)
    assert report.flagged == () and report.edits == 0 and session.store.version == version
    judged = [q for f in report.frames for q in f.objects if np.isfinite(q.depth_residual_mm)]
    assert len(judged) >= 20
    assert max(q.depth_residual_mm for q in judged) < 2.0  # sensor noise only
    assert min(q.mask_iou for q in judged) > 0.75


def test_a_label_2_cm_off_in_one_frame_is_flagged_and_human_states_stay(session):
    store, frame_ids = session.store, session.sequence.frame_ids
    object_id = next(iter(store.labels.objects))
    label = store.labels.objects[object_id]
    key = 3
    moved = label.world_pose.copy()
    moved[:3, 3] += session.reconstruction.camera_to_world[key][:3, 0] * 0.02  # 2 cm along the image's x
    store.set_object_frame(object_id, frame_ids[key], world_pose=moved, flags=("colour_check",), status="bad")
    store.set_frame_status(frame_ids[key], status="ok", flags=("by_hand",))
    report = review_frames(session)
    assert report.flagged == (key,) and report.edits == 1
    quality = next(q for q in report.frames[key].objects if q.object_id == object_id)
    assert quality.depth_residual_mm > 5.0 and "depth_residual" in quality.flags
    labels = store.labels
    entry = labels.objects[object_id].frames[frame_ids[key]]
    np.testing.assert_allclose(entry.world_pose, moved, atol=1e-12)  # the override stays
    assert entry.status == "bad" and "colour_check" in entry.flags and "depth_residual" in entry.flags
    assert labels.frames[frame_ids[key]]["status"] == "ok"  # a human's status is never overwritten
    assert set(labels.frames[frame_ids[key]]["flags"]) == {"by_hand"} | set(report.frames[key].flags)
    # the review is one undo step
    store.undo()
    assert store.labels.frames[frame_ids[key]]["flags"] == ("by_hand",)
    store.redo()
    # fixed by hand: the next review clears its own flags and keeps the rest
    store.set_object_frame(object_id, frame_ids[key], flags=store.labels.objects[object_id].frames[frame_ids[key]].flags,
                           status="bad")
    assert review_frames(session).flagged == ()
    entry = store.labels.objects[object_id].frames[frame_ids[key]]
    assert entry.world_pose is None and entry.flags == ("colour_check",) and entry.status == "bad"
    assert store.labels.frames[frame_ids[key]] == {"status": "ok", "flags": ("by_hand",)}


def test_a_frame_without_depth_is_flagged_missing_depth(tiny_sequence, tmp_path):
    copy = tmp_path / "real" / "test" / "scene_1"
    shutil.copytree(tiny_sequence / "real" / "test" / "scene_1", copy)
    write_depth(copy / "0005_depth.png", np.zeros((120, 160), np.float32))
    with _labelled_session(copy, tmp_path / "project", tiny_sequence / "gts",
                           tiny_sequence / "obj_models" / "real_test") as session:
        report = review_frames(session)
        assert report.flagged == (5,)
        assert "missing_depth" in report.frames[5].flags
        assert all(q.flags == ("missing_depth",) for q in report.frames[5].objects if q.pixels >= 30)
        assert session.store.labels.frames[session.sequence.frame_ids[5]]["flags"] == ("missing_depth",)
        # measuring alone writes nothing
        version = session.store.version
        assert measure_frames(session, frames=[5])[0].flags == ("missing_depth",)
        assert session.store.version == version
    assert set(REVIEW_FLAGS) >= {"missing_depth", "depth_residual", "mask_edges", "reprojection", "occluded"}
