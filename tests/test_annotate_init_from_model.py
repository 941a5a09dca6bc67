"""Object initialisation from the model: detections lifted to the world, snapped upright, duplicates skipped.

No trained checkpoint is available to the tests, so the predictor is a stand-in that returns the
generated sequence's ground truth as ``Detection`` objects: what is tested is the engine around it.
"""

from __future__ import annotations

import numpy as np
import pytest

from annotate.init_from_model import propose_objects
from annotate.sequence_eval import truth_objects
from annotate.session import AnnotationSession
from nocs_studio.categories import is_symmetric
from nocs_studio.detection import Detection, FitReport
from nocs_studio.geometry import make_transform


class GroundTruthPredictor:
    """``predict`` returns the frame's GT objects (recognised by their colour image) as detections."""

    def __init__(self, frames, *, scores: dict[int, float] | None = None, drop_pose: tuple[int, ...] = ()):
        self.frames = frames
        self.scores = scores or {}
        self.drop_pose = drop_pose

    def predict(self, rgb, depth_m, intrinsics):
        frame = next(f for f in self.frames if np.array_equal(f.rgb, rgb))
        out = []
        for inst in frame.gt.objects():
            if inst.pose is None or inst.mask.sum() < 20:
                continue
            rows, cols = np.nonzero(inst.mask)
            box = np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], np.float32)
            out.append(Detection(inst.class_id, self.scores.get(inst.instance_id, 0.9), box, inst.mask,
                                 np.zeros(inst.mask.shape + (3,), np.float32),
                                 None if inst.instance_id in self.drop_pose else inst.pose, FitReport(ok=True)))
        return out


@pytest.fixture(scope="module")
def opened(tiny_sequence, tmp_path_factory):
    folder = tiny_sequence / "real" / "test" / "scene_1"
    session = AnnotationSession.open(folder, project_dir=tmp_path_factory.mktemp("project"),
                                     gts_dir=tiny_sequence / "gts")
    frames = list(session.sequence)
    yield session, frames, truth_objects(frames, session.sequence.camera_to_world)
    session.close()


def _truth_world_pose(frames, camera_to_world, instance_id, frame_index):
    inst = next(i for i in frames[frame_index].gt.objects() if i.instance_id == instance_id)
    return camera_to_world[frame_index] @ make_transform(inst.pose.rotation, inst.pose.translation), inst.pose.size_m


def test_the_lifted_pose_is_the_world_pose_seen_from_every_other_frame(opened):
    session, frames, _ = opened
    poses = session.reconstruction.camera_to_world
    np.testing.assert_allclose(poses, session.sequence.camera_to_world, atol=1e-12)  # the sequence's own poses
    key = 2
    proposals = propose_objects(GroundTruthPredictor(frames), session.sequence, session.reconstruction, key)
    shown = [i for i in frames[key].gt.objects() if i.pose is not None and i.mask.sum() >= 20]
    assert len(proposals) == len(shown) >= 3
    for proposal in proposals:
        inst = next(i for i in shown if i.pose is proposal.detection.pose)
        # the same still object seen from another frame, lifted through that frame's camera pose
        other = next(k for k in range(len(frames)) if k != key
                     and any(i.instance_id == inst.instance_id and i.pose is not None for i in frames[k].gt.objects()))
        world, size = _truth_world_pose(frames, poses, inst.instance_id, other)
        np.testing.assert_allclose(proposal.lifted_pose, world, atol=1e-6)
        np.testing.assert_allclose(proposal.lifted_size_m, size, atol=1e-9)
        # snapped: upright on the estimated table, still where the object is
        plane = session.reconstruction.plane
        assert proposal.snapped
        np.testing.assert_allclose(proposal.world_pose[:3, 1], plane.normal, atol=1e-9)
        bottom = proposal.world_pose[:3, 3] - proposal.size_m[1] / 2 * plane.normal
        assert abs(plane.height(bottom[None])[0]) < 1e-9
        assert np.linalg.norm(proposal.world_pose[:3, 3] - world[:3, 3]) < 0.01
        if is_symmetric(inst.class_id):
            assert proposal.size_m[0] == pytest.approx(proposal.size_m[2])
            np.testing.assert_allclose(proposal.world_pose[:3, :3], plane.frame(world[:3, 3])[:3, :3], atol=1e-9)
        else:
            assert np.degrees(np.arccos(np.clip((np.trace(proposal.world_pose[:3, :3] @ world[:3, :3].T) - 1) / 2,
                                                -1, 1))) < 2.0
            np.testing.assert_allclose(proposal.size_m, size, atol=1e-9)


def test_low_scores_failed_fits_and_duplicates_are_skipped(opened, tmp_path):
    session, frames, truths = opened
    key = 2
    shown = [i for i in frames[key].gt.objects() if i.pose is not None and i.mask.sum() >= 20]
    low, unfitted = shown[0].instance_id, shown[1].instance_id
    predictor = GroundTruthPredictor(frames, scores={low: 0.3}, drop_pose=(unfitted,))
    proposals = propose_objects(predictor, session.sequence, session.reconstruction, key, min_score=0.5)
    assert len(proposals) == len(shown) - 2
    assert [p.score for p in proposals] == sorted((p.score for p in proposals), reverse=True)

    store = session.store
    before = len(store.labels.objects)
    added = session.add_objects_from_model(GroundTruthPredictor(frames), key)
    labels = store.labels
    assert len(added) == len(shown) and len(labels.objects) == before + len(shown)
    assert all(labels.objects[i].status == "draft" for i in added)
    # every frame again: only objects not seen in the keyframe are new, nothing is added twice
    for index in range(len(frames)):
        session.add_objects_from_model(GroundTruthPredictor(frames), index)
    labels = store.labels
    visible = {t.instance_id for t in truths}
    assert len(labels.objects) == before + len(visible)
    for truth in truths:  # each object labelled once, near its true centre
        distances = [np.linalg.norm(o.world_pose[:3, 3] - truth.world_pose[:3, 3]) for o in labels.objects.values()]
        assert sum(d < 0.01 for d in distances) == 1
