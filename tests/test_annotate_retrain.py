"""Retraining: a background fine-tuning job on an annotation export, its progress, its result, and cancel."""

from __future__ import annotations

import hashlib
import os
import time

import numpy as np
import pytest

from annotate.retrain import CAMERA_CACHE, COMPLETE_MARKER, RetrainJob
from annotate.sequence_eval import truth_objects
from annotate.session import AnnotationSession
from nocs_studio.errors import DataError

pytestmark = pytest.mark.slow


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def inputs(tiny_sequence, tmp_path_factory):
    """An export of the tiny sequence's true labels and a random-weights ``cpu`` checkpoint."""
    import torch

    from nocs_studio.model import build_model
    from nocs_studio.model.checkpoint import save_checkpoint

    root = tmp_path_factory.mktemp("retrain")
    scans = tiny_sequence / "obj_models" / "real_test"
    with AnnotationSession.open(tiny_sequence / "real" / "test" / "scene_1", project_dir=root / "project",
                                gts_dir=tiny_sequence / "gts") as session:
        for truth in truth_objects(list(session.sequence), session.sequence.camera_to_world):
            session.store.add_object(class_id=truth.class_id, world_pose=truth.world_pose, size_m=truth.size_m,
                                     instance_name=truth.model_id, mesh_path=str(scans / f"{truth.model_id}.obj"))
        session.export(root / "export")
    torch.manual_seed(0)
    base = root / "base.pt"
    save_checkpoint(base, build_model("cpu", min_size=120, max_size=160))
    return root, root / "export", base


def test_a_retrain_job_finishes_with_a_loadable_checkpoint_and_both_validations(inputs):
    from nocs_studio.model.checkpoint import read_checkpoint
    from nocs_studio.pipeline import Predictor
    from nocs_studio.train.validate import VAL_METRICS

    root, export, base = inputs
    before = _digest(base)
    job = RetrainJob.start(export, base, root / "runs" / "first", steps=3, val_frames=1, camera_frames=2,
                           camera_scale=0.25, batch_size=1, device="cpu", threads=1)
    assert job.state == "running"
    assert job.wait(300) == "finished", (job.message, job.log_tail(10))
    assert (root / "runs" / CAMERA_CACHE / COMPLETE_MARKER).is_file()  # generated once, into the cache
    progress = job.progress()
    assert (progress.step, progress.total, progress.fraction, progress.phase) == (3, 3, 1.0, "done")
    assert progress.loss is not None and np.isfinite(progress.loss)
    metrics = job.metrics()
    assert set(metrics["new"]) == set(VAL_METRICS) and set(metrics["base"]) == set(VAL_METRICS)
    assert metrics["val_is_train"] is True
    predictor = Predictor.load(job.checkpoint, device="cpu")
    assert predictor.config.min_size == 120  # built as the base checkpoint was
    new_weights, base_weights = read_checkpoint(job.checkpoint)["state_dict"], read_checkpoint(base)["state_dict"]
    assert any(not np.array_equal(new_weights[k].numpy(), base_weights[k].numpy()) for k in base_weights)
    assert _digest(base) == before
    assert any("train" in line for line in job.log_tail(50))
    with pytest.raises(DataError, match="not empty"):
        RetrainJob.start(export, base, root / "runs" / "first", steps=3)


def test_cancel_stops_the_job_and_leaves_the_base_and_earlier_runs(inputs):
    root, export, base = inputs
    before = _digest(base)
    earlier = root / "runs" / "first" / "model.pt"
    earlier_digest = _digest(earlier) if earlier.is_file() else None
    job = RetrainJob.start(export, base, root / "runs" / "long", steps=100_000, val_frames=1, camera_frames=2,
                           camera_scale=0.25, batch_size=1, device="cpu", threads=1)
    deadline = time.monotonic() + 120
    while job.progress().phase != "train" and job.state == "running" and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(1.0)
    pid = job.pid
    assert job.state == "running" and job.progress().phase == "train" and pid is not None
    job.cancel()
    with pytest.raises(ProcessLookupError):  # the training process group is gone
        os.killpg(pid, 0)
    assert job.state == "cancelled" and job.checkpoint is None and job.metrics() is None
    assert not (root / "runs" / "long" / "model.pt").exists()
    assert _digest(base) == before
    if earlier_digest is not None:
        assert _digest(earlier) == earlier_digest
