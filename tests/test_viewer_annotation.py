"""The viewer's annotation mode without a browser: its geometry, and its actions driven as the buttons drive them."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from annotate.sequence_eval import _interior_pixel, truth_objects
from annotate.session import AnnotationSession
from nocs_studio.categories import MUG
from nocs_studio.geometry import rotation_angle_deg
from nocs_studio.io.dataset import open_nocs_dataset, open_nocs_sequence
from viewer.annotation_geometry import (
    heading_frame,
    pick_along_ray,
    rotation_to_z_up,
    upright_pose,
    upright_rotation,
    yaw_of,
)

pytest.importorskip("viser")


# -- geometry ------------------------------------------------------------------------------------


@pytest.mark.parametrize("up", [(0, 0, 1), (0, -1, 0), (0.3, -0.9, 0.2), (0, 0, -1)])
def test_the_display_rotation_takes_up_to_plus_z(up):
    up = np.asarray(up, float) / np.linalg.norm(up)
    rotation = rotation_to_z_up(up)
    np.testing.assert_allclose(rotation @ up, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0)


def test_yaw_round_trips_and_upright_boxes_stand_on_up():
    up = np.array([0.1, -0.95, 0.3]) / np.linalg.norm([0.1, -0.95, 0.3])
    for yaw in (-2.5, -0.3, 0.0, 0.7, 3.0):
        rotation = upright_rotation(yaw, up)
        np.testing.assert_allclose(rotation[:, 1], up, atol=1e-12)  # the object's y is up
        assert yaw_of(rotation, up) == pytest.approx(yaw)
    # a quarter turn moves the x axis onto the heading frame's -z (R_y(-yaw) convention of the engine)
    np.testing.assert_allclose(upright_rotation(np.pi / 2, up)[:, 0], heading_frame(up)[:, 2], atol=1e-12)
    pose = upright_pose([1.0, 2.0, 3.0], 0.5, up)
    np.testing.assert_allclose(pose[:3, 3], [1, 2, 3])


def test_the_pick_is_the_first_point_along_the_ray():
    points = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 1.0], [0.0, 0.05, 0.5], [0.0, 0.0, -1.0]])
    assert pick_along_ray(points, np.zeros(3), np.array([0.0, 0.0, 3.0])) == 1  # not behind, not off the ray
    # on the first surface, the point nearest the ray wins over a slightly nearer neighbour
    slanted = np.array([[0.006, 0.0, 0.99], [0.0, 0.0, 1.0], [0.0, 0.0, 1.5]])
    assert pick_along_ray(slanted, np.zeros(3), np.array([0.0, 0.0, 1.0])) == 1
    assert pick_along_ray(points, np.zeros(3), np.array([0.0, 1.0, 0.0])) is None
    # the tolerance grows with the distance: 4 mm + 8 mm per metre by default
    off = np.array([[0.015, 0.0, 1.0]])
    assert pick_along_ray(off, np.zeros(3), np.array([0, 0, 1.0])) is None
    assert pick_along_ray(off * [1, 1, 2], np.zeros(3), np.array([0, 0, 1.0])) == 0  # 15 mm at 2 m is within 20 mm
    assert pick_along_ray(off, np.zeros(3), np.array([0, 0, 1.0]), tolerance_per_m=0.015) == 0


# -- the app ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def truth(tiny_sequence):
    folder = tiny_sequence / "real" / "test" / "scene_1"
    sequence = open_nocs_sequence(folder, gts_dir=tiny_sequence / "gts")
    frames = list(sequence)
    mug = next(t for t in truth_objects(frames, sequence.camera_to_world) if t.class_id == MUG)
    inst = next(i for i in frames[mug.best_frame].gt.objects() if i.instance_id == mug.instance_id)
    scan = tiny_sequence / "obj_models" / "real_test" / f"{mug.model_id}.obj"
    return folder, mug, _interior_pixel(inst.mask), scan


def _open_app(folder, project, **kwargs):
    from viewer.annotation_app import AnnotationApp

    return AnnotationApp(AnnotationSession.open(folder, project_dir=project), port=0, poll_s=0, **kwargs)


@pytest.fixture(scope="module")
def app(truth, tmp_path_factory):
    folder = truth[0]
    app = _open_app(folder, tmp_path_factory.mktemp("annotation") / "project")
    yield app
    app.stop()


def _ray_through(app, u, v):
    """The world ray of pixel (u, v) of the shown frame: what the browser sends for a click there."""
    k = app.session.sequence[app.frame_index].intrinsics
    pose = app.session.reconstruction.camera_to_world[app.frame_index]
    return pose[:3, 3], pose[:3, :3] @ np.array([(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0])


def _add_scanned_mug(app, truth, offset=(0.0, 0.0, 0.0)):
    """A mug with its scan at the truth's pose (plus ``offset``), added straight to the store, selected."""
    _, mug, _, scan = truth
    pose = mug.world_pose.copy()
    pose[:3, 3] += offset
    oid = app.store.add_object(class_id=MUG, world_pose=pose, size_m=mug.size_m, mesh_path=str(scan),
                               instance_name=f"mug{app.store.version}")
    app.select(oid)
    return oid


@pytest.mark.slow
def test_a_click_in_3d_adds_the_object_under_it(app, truth):
    _, mug, (u, v), _ = truth
    app.show_frame(mug.best_frame)
    origin, direction = _ray_through(app, u, v)
    picked = app.scene.pick(origin, direction)
    assert picked is not None and abs(picked[0] - u) <= 1 and abs(picked[1] - v) <= 1
    app.objects.object_class.value = "mug"
    assert app.click(origin, direction) is None  # not armed: a click only selects, and nothing is there yet
    app.arm_click()
    oid = app.click(origin, direction)
    assert oid is not None and not app.armed and app.selected == oid
    label = app.store.labels.objects[oid]
    assert label.class_id == MUG and label.status == "refined"
    # the template's box, refined, lands on the truth (the scan would do better: test_annotate_session)
    assert np.linalg.norm(label.world_pose[:3, 3] - mug.world_pose[:3, 3]) < 0.015
    assert app.overlay.pixels(oid) > 50
    assert app.scene.box_names() and "added" in app.message
    # clicking the same spot unarmed selects it again after clearing the selection
    app.select(None)
    assert app.click(origin, direction) == oid and app.selected == oid


def test_a_click_that_hits_nothing_is_an_error_message_not_an_exception(app):
    origin, direction = _ray_through(app, 10, 10)
    before = app.store.version
    app.arm_click()
    assert app.click(origin, -direction) is None  # away from the scene
    assert app.message.startswith("**error**") and app.armed and app.store.version == before
    app.armed = False


def test_box_inputs_set_an_upright_box_and_undo_restores_it(app, truth):
    oid = _add_scanned_mug(app, truth)
    before = app.store.labels.objects[oid]
    position = before.world_pose[:3, 3] + [0.01, 0.0, 0.0]
    app.objects.frame_only.value = False
    app.apply_box(position, 30.0, before.size_m * 1.1)
    after = app.store.labels.objects[oid]
    np.testing.assert_allclose(after.world_pose, upright_pose(position, np.deg2rad(30.0), app.up), atol=1e-9)
    np.testing.assert_allclose(after.size_m, before.size_m * 1.1)
    assert float(app.objects.yaw.value) == pytest.approx(30.0)  # the inputs show the new box
    assert not app.history.undo.disabled and app.history.redo.disabled
    app.undo()
    restored = app.store.labels.objects[oid]
    np.testing.assert_allclose(restored.world_pose, before.world_pose, atol=1e-12)
    np.testing.assert_allclose(restored.size_m, before.size_m)
    assert not app.history.redo.disabled
    app.redo()
    np.testing.assert_allclose(app.store.labels.objects[oid].size_m, before.size_m * 1.1)


def test_a_bad_size_is_refused_with_a_message(app, truth):
    _add_scanned_mug(app, truth)
    before = app.store.version
    app.apply_box(np.zeros(3), 0.0, np.array([0.1, -0.1, 0.1]))
    assert app.message.startswith("**error**") and "positive" in app.message and app.store.version == before


def test_this_frame_only_overrides_the_pose_in_the_shown_frame(app, truth):
    _, mug, _, _ = truth
    oid = _add_scanned_mug(app, truth)
    app.show_frame(2)
    frame_id = app.frame_id
    world = app.store.labels.objects[oid].world_pose
    moved = upright_pose(world[:3, 3] + [0.0, 0.0, 0.02], yaw_of(world[:3, :3], app.up), app.up)
    app.objects.frame_only.value = True
    try:
        app.apply_box(moved[:3, 3], np.rad2deg(yaw_of(world[:3, :3], app.up)), mug.size_m)
    finally:
        app.objects.frame_only.value = False
    label = app.store.labels.objects[oid]
    np.testing.assert_allclose(label.world_pose, world, atol=1e-12)  # the object itself did not move
    np.testing.assert_allclose(label.frames[frame_id].world_pose, moved, atol=1e-9)
    assert "overridden" in app.objects.info.content
    # the overlay of this frame renders the override: its camera-frame pose is the moved one
    index = app.overlay.object_ids.index(oid)
    camera = app.session.reconstruction.camera_to_world[app.frame_index]
    expected = np.linalg.inv(camera) @ moved
    np.testing.assert_allclose(app.overlay.rendered.poses[index].translation, expected[:3, 3], atol=1e-6)
    app.show_frame(3)  # another frame keeps the object's pose
    np.testing.assert_allclose(app.pose_shown(app.store.labels.objects[oid]), world, atol=1e-12)
    app.show_frame(2)
    app.clear_override()
    assert frame_id not in app.store.labels.objects[oid].frames


def test_the_gizmo_follows_live_and_saves_when_the_drag_ends(app, truth):
    oid = _add_scanned_mug(app, truth)
    world = app.store.labels.objects[oid].world_pose
    dragged = world.copy()
    dragged[:3, 3] += [0.03, 0.0, 0.0]
    before = app.store.version
    app.move_gizmo(dragged, final=False)
    assert app.store.version == before  # no edit while dragging
    shown = app.scene._boxes[list(app.store.labels.objects).index(oid)].points
    assert np.asarray(shown).mean(axis=(0, 1))[0] > world[0, 3]  # but the box moved
    app.move_gizmo(dragged, final=True)
    assert app.store.version == before + 1
    np.testing.assert_allclose(app.store.labels.objects[oid].world_pose, dragged, atol=1e-12)
    np.testing.assert_allclose(app.scene.gizmo_pose(), dragged, atol=1e-6)


def test_statuses_are_set_once_and_echoes_are_ignored(app, truth):
    oid = _add_scanned_mug(app, truth)
    app.set_object_status("reviewed")
    assert app.store.labels.objects[oid].status == "reviewed"
    version = app.store.version
    app.set_object_status("reviewed")  # what the dropdown's echo does
    app.set_frame_status(app.store.labels.frames.get(app.frame_id, {"status": "unreviewed"})["status"])
    assert app.store.version == version
    app.set_frame_status("bad")
    assert app.store.labels.frames[app.frame_id]["status"] == "bad" and "bad" in app.review.where.content
    app.set_frame_status("ok")
    assert app.store.labels.frames[app.frame_id]["status"] == "ok"
    app.set_object_status("rejected")
    assert oid not in app.overlay.object_ids  # rejected objects are not rendered (nor exported)


def test_refine_moves_a_shifted_box_back_to_the_scan(app, truth):
    _, mug, _, _ = truth
    oid = _add_scanned_mug(app, truth, offset=(0.012, 0.0, -0.008))
    app.refine()
    label = app.store.labels.objects[oid]
    assert label.status == "refined" and "refined" in app.message
    assert np.linalg.norm(label.world_pose[:3, 3] - mug.world_pose[:3, 3]) < 0.004
    assert rotation_angle_deg(label.world_pose[:3, :3], mug.world_pose[:3, :3]) < 3.0


def test_remove_and_nothing_selected(app, truth):
    oid = _add_scanned_mug(app, truth)
    app.remove()
    assert oid not in app.store.labels.objects and app.selected is None
    assert app.objects.selector.value == "(none)" and app.objects.refine.disabled
    app.refine()
    assert app.message == "**error**: select an object first"
    app.undo()
    assert oid in app.store.labels.objects


def test_export_writes_a_dataset_the_reader_opens(app, tmp_path):
    labels = app.store.labels
    shown = [oid for oid, lab in labels.objects.items() if lab.status != "rejected"]
    summary = app.export(tmp_path / "export")
    assert summary is not None and summary.frames == len(app.session.sequence) and summary.objects == len(shown)
    assert "exported" in app.export_panel.result.content and not app.export_panel.export.disabled
    dataset = open_nocs_dataset(tmp_path / "export", gts_dir=tmp_path / "export" / "gts")
    assert len(dataset) == len(app.session.sequence)
    frame = dataset[app.frame_index]
    assert len(frame.gt.instances) == summary.objects
    assert app.export("  ") is None and app.message == "**error**: give an export folder"


def test_a_second_app_on_the_project_sees_the_first_ones_edits(app, truth):
    folder = truth[0]
    other = _open_app(folder, app.session.project_dir)
    try:
        oid = _add_scanned_mug(app, truth, offset=(0.0, 0.0, 0.05))
        assert oid not in other.store.labels.objects
        assert other.poll_remote() >= 1
        assert oid in other.store.labels.objects
        assert any(option.startswith(f"{oid}:") for option in other.objects.selector.options)
        other.select(oid)
        other.set_object_status("reviewed")
        app.poll_remote()
        assert app.store.labels.objects[oid].status == "reviewed"
    finally:
        other.stop()


def test_the_serve_command_refuses_mixed_options_and_serves_on_localhost(truth, tmp_path, capsys):
    from nocs_studio.cli import main
    from viewer.annotation_serve import serve_annotation

    folder = truth[0]
    assert main(["annotate", str(folder), "--serve", "--export", str(tmp_path / "e")]) == 2
    error = capsys.readouterr().err
    assert "--serve" in error and "Traceback" not in error
    assert main(["annotate", str(folder), "--serve", "--model", str(tmp_path / "none.pt")]) == 2
    assert "none.pt" in capsys.readouterr().err
    stop, ready = threading.Event(), threading.Event()
    thread = threading.Thread(target=serve_annotation, args=(folder,), daemon=True,
                              kwargs={"project_dir": tmp_path / "p", "port": 0, "stop_event": stop, "ready": ready})
    thread.start()
    try:
        assert ready.wait(60)
    finally:
        stop.set()
        thread.join(30)
    assert not thread.is_alive()
    assert "annotation at http://127.0.0.1:" in capsys.readouterr().out
    assert (tmp_path / "p" / "journal.jsonl").exists() or (tmp_path / "p" / "project.json").exists()


class _MugPredictor:
    """A stand-in for ``Predictor``: the frame's GT mug as its one detection (no trained checkpoint in tests)."""

    def __init__(self, frames):
        self.frames = frames

    def predict(self, rgb, depth_m, intrinsics):
        from nocs_studio.detection import Detection, FitReport

        frame = next(f for f in self.frames if np.array_equal(f.rgb, rgb))
        inst = next(i for i in frame.gt.objects() if i.class_id == MUG)
        rows, cols = np.nonzero(inst.mask)
        box = np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], np.float32)
        return [Detection(MUG, 0.9, box, inst.mask, np.zeros(inst.mask.shape + (3,), np.float32), inst.pose,
                          FitReport(ok=True))]


def test_propose_from_model_adds_the_detections_once(truth, tmp_path):
    if not hasattr(AnnotationSession, "add_objects_from_model"):
        pytest.skip("the engine has no add_objects_from_model")
    folder, mug, _, _ = truth
    app = _open_app(folder, tmp_path / "project")
    try:
        assert not app.objects.from_model.visible  # no checkpoint: no button
        app.set_checkpoint(tmp_path / "model.pt")
        assert app.objects.from_model.visible
        app._predictor = _MugPredictor(list(open_nocs_sequence(folder, gts_dir=folder.parents[2] / "gts")))
        app.show_frame(mug.best_frame)
        added = app.propose_from_model()
        assert len(added) == 1 and app.selected == added[0]
        label = app.store.labels.objects[added[0]]
        assert label.class_id == MUG and label.status == "draft"
        assert np.linalg.norm(label.world_pose[:3, 3] - mug.world_pose[:3, 3]) < 0.005
        assert app.propose_from_model() == [] and "duplicates" in app.message
    finally:
        app.stop()


class _FakeJob:
    """What the Retrain panel reads of an ``annotate.retrain.RetrainJob``, scripted."""

    def __init__(self, out_dir):
        from annotate.retrain import RetrainProgress

        self.out_dir, self.state, self.message = out_dir, "running", "training"
        self._progress = RetrainProgress("train", 1, 4, 1.25, None)
        self._checkpoint = out_dir / "model.pt"

    def progress(self):
        return self._progress

    def log_tail(self, n=20):
        return ["step 1/4 loss 1.25"][-n:]

    @property
    def checkpoint(self):
        return self._checkpoint if self.state == "finished" else None

    def metrics(self):
        return {"new": {"mAP_3D50": 0.5}, "base": {"mAP_3D50": 0.25}, "val_is_train": True}


def test_the_retrain_panel_shows_progress_and_lists_the_new_checkpoint(app, tmp_path):
    pytest.importorskip("annotate.retrain")
    panel = app.retrain_panel
    assert panel is not None
    before = app.checkpoint
    panel.start_reported()  # no checkpoint given to this app
    assert panel.status.content.startswith("**error**")
    panel.job = job = _FakeJob(tmp_path / "run")
    assert panel.update() is True
    assert panel.progress.value == pytest.approx(25.0) and "step 1/4" in panel.status.content
    assert "loss 1.25" in panel.log.content
    job.state = "finished"
    assert panel.update() is False
    assert str(job.checkpoint) in panel.model.options and str(job.checkpoint) in panel.status.content
    assert "0.500" in panel.status.content and "0.250" in panel.status.content
    panel.model.value = str(job.checkpoint)  # choosing it makes it the model of the proposals
    panel._choose(str(panel.model.value))
    assert app.checkpoint == job.checkpoint
    app.checkpoint = before


# -- review ------------------------------------------------------------------------------------------


@pytest.fixture
def labelled_app(tiny_sequence, tmp_path):
    """An app whose objects are the sequence's true objects with their scans (correct labels in every frame)."""
    from viewer.annotation_app import AnnotationApp

    folder = tiny_sequence / "real" / "test" / "scene_1"
    session = AnnotationSession.open(folder, project_dir=tmp_path / "project", gts_dir=tiny_sequence / "gts")
    scans = tiny_sequence / "obj_models" / "real_test"
    for truth in truth_objects(list(session.sequence), session.sequence.camera_to_world):
        session.store.add_object(class_id=truth.class_id, world_pose=truth.world_pose, size_m=truth.size_m,
                                 instance_name=truth.model_id, mesh_path=str(scans / f"{truth.model_id}.obj"),
                                 handle_visible=truth.handle_visible)
    app = AnnotationApp(session, port=0, poll_s=0)
    yield app
    app.stop()


def _reviewed(app):
    thread = app.start_review()
    assert thread is not None
    thread.join(120)
    assert not thread.is_alive()
    return app.last_review


def test_review_all_frames_of_correct_labels_flags_nothing_and_shows_the_numbers(labelled_app):
    app = labelled_app
    version = app.store.version
    report = _reviewed(app)
    assert len(report.frames) == len(app.session.sequence) and report.flagged == ()
    assert report.edits == 0 and app.store.version == version  # nothing to write
    panel = app.review
    assert "8 frames" in panel.review_result.content and "no frame flagged" in panel.review_result.content
    assert not panel.review_progress.visible and not panel.review_all.disabled
    assert panel.review_progress.value == pytest.approx(100.0)
    # the shown frame's numbers are the review's (kept: showing the frame again measures nothing)
    shown = report.frames[app.frame_index]
    assert app.frame_quality() is shown
    judged = [q for q in shown.objects if np.isfinite(q.depth_residual_mm)]
    assert judged and all(q.depth_residual_mm < 2.0 and q.mask_iou > 0.75 for q in judged)
    for q in judged:
        assert f"{q.object_id} " in panel.quality.content
        assert f"residual {q.depth_residual_mm:.1f} mm, mask IoU {q.mask_iou:.2f}" in panel.quality.content
    assert "no flag" in panel.quality.content
    assert app.jump_to_flagged(1) is None and app.jump_to_flagged(-1) is None
    assert "no frame has a flag" in app.message and app.frame_index == 0


def test_a_2cm_override_is_measured_at_once_flagged_by_the_review_and_found_by_next_flagged(labelled_app):
    app = labelled_app
    key = 3
    oid = next(iter(app.store.labels.objects))
    app.show_frame(key)
    app.select(oid)
    before = next(q for q in app.frame_quality().objects if q.object_id == oid)
    assert before.depth_residual_mm < 2.0 and before.flags == ()
    moved = app.store.labels.objects[oid].world_pose.copy()
    moved[:3, 3] += app.session.reconstruction.camera_to_world[key][:3, 0] * 0.02  # 2 cm along the image's x
    app.objects.frame_only.value = True
    try:
        app.move_gizmo(moved, final=True)  # the gizmo's drag ends: an override in this frame only
    finally:
        app.objects.frame_only.value = False
    # the shown frame's numbers follow the edit without a review
    after = next(q for q in app.frame_quality().objects if q.object_id == oid)
    assert after.depth_residual_mm > 5.0 and "depth_residual" in after.flags
    line = next(x for x in app.review.quality.content.splitlines() if x.startswith(f"- {oid} "))
    assert f"residual {after.depth_residual_mm:.1f} mm" in line and "depth_residual" in line
    assert "flags: " not in app.review.where.content  # not stored until a review
    assert app.jump_to_flagged(1) is None
    # the review flags that frame (and only it), and the flagged-frame buttons find it from either side
    app.show_frame(0)
    report = _reviewed(app)
    assert report.flagged == (key,) and report.edits == 1
    summary = app.review.review_result.content
    assert "**1 flagged**" in summary and "depth_residual 1" in summary
    assert "depth_residual" in app.store.labels.frames[app.session.sequence.frame_ids[key]]["flags"]
    assert app.jump_to_flagged(1) == key and app.frame_index == key and int(app.review.frame.value) == key
    assert "depth_residual" in app.review.where.content
    assert app.jump_to_flagged(1) == key  # the only one: next wraps around to it
    app.show_frame(6)
    assert app.jump_to_flagged(-1) == key
    app.show_frame(1)
    assert app.jump_to_flagged(-1) == key  # backwards, wrapping past frame 0
    # the review is one undo step: undone, no frame has a flag
    app.undo()
    assert app.jump_to_flagged(1) is None


def test_the_review_runs_in_the_background_and_the_ui_stays_usable(labelled_app, monkeypatch):
    import viewer.annotation_app as module

    app, real, seen = labelled_app, module.review_frames, []

    def observed_review(session, *, progress, **kwargs):
        def observed(done, total):
            if done == 1:  # mid-review: another callback shows a frame, and a second click is refused
                shown = threading.Thread(target=app.show_frame, args=(6,))
                shown.start()
                shown.join(60)
                seen.append((not shown.is_alive(), app.frame_index, app.review.review_all.disabled,
                             app.review.review_progress.visible))
                seen.append(app.start_review())
            progress(done, total)
        return real(session, progress=observed, **kwargs)

    monkeypatch.setattr(module, "review_frames", observed_review)
    report = _reviewed(app)
    assert seen == [(True, 6, True, True), None]
    assert app.message == "**error**: a review is already running"
    assert report is not None and len(report.frames) == 8 and not app.review.review_all.disabled
    assert app.review_all_frames() is not None  # the lock was released: the synchronous form runs too


def test_the_review_texts_show_the_numbers_and_count_frames_per_flag():
    from annotate.quality import FrameQuality, ObjectQuality, ReviewReport
    from viewer.annotation_panels import quality_text, review_summary

    nan = float("nan")
    bad = ObjectQuality("obj-1", 400, 0.25, 1.0, 12.34, 0.612, 3.21, ("depth_residual", "mask_edges"))
    small = ObjectQuality("obj-2", 12, 0.0, nan, nan, nan, nan, ())
    frame = FrameQuality(3, "0003", 0.9, False, (bad, small), ("depth_residual", "mask_edges", "untracked"))
    text = quality_text(frame, {"obj-1": "obj-1 mug"})
    assert "depth on 90% of pixels, camera pose predicted" in text
    assert "flags **depth_residual, mask_edges, untracked**" in text
    assert ("- obj-1 mug: residual 12.3 mm, mask IoU 0.61, reprojection 3.2 px, 25% hidden: "
            "**depth_residual, mask_edges**") in text
    assert "- obj-2: not judged (12 px, depth on 0%): ok" in text
    clean = FrameQuality(0, "0000", 1.0, True, (), ())
    report = ReviewReport((clean, frame, FrameQuality(5, "0005", 0.0, True, (), ("missing_depth", "untracked"))), 1)
    assert review_summary(report) == ("Reviewed 3 frames: **2 flagged** (untracked 2, depth_residual 1, mask_edges 1, "
                                      "missing_depth 1) (Undo removes the flags).")
    assert review_summary(ReviewReport((clean,), 0)) == "Reviewed 1 frame: **no frame flagged**."
