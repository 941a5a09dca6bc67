"""Periodic validation: predict a validation dataset with the model being trained and evaluate it."""

from __future__ import annotations

from pathlib import Path

VAL_METRICS = ("3D50", "5deg5cm", "10deg5cm")
"""The metrics logged per validation (mean over the classes present)."""


class Validator:
    """Predicts the first ``frames`` frames of ``path`` (GT from the ``gts`` folder next to it).

    Args:
        path: a NOCS dataset with GT poses (e.g. ``nocs-studio generate --split val`` output).
        frames: frames used per validation.
        protocol: evaluation protocol (``exact``, ``fixed``, ``nocs2019``).
    """

    def __init__(self, path: str | Path, *, frames: int, protocol: str = "exact"):
        from ..io.dataset import find_gts_dir, open_nocs_dataset

        self.dataset = open_nocs_dataset(path, gts_dir=find_gts_dir(path))
        self.frames = min(frames, len(self.dataset))
        self.protocol = protocol

    def __call__(self, model) -> dict:
        """``{metric: AP percent or None}`` of the mean, for ``VAL_METRICS``; ``model`` is left in training mode."""
        from ..evaluate import evaluate
        from ..pipeline import Predictor
        from ..predict_dataset import detections_to_result, frame_ground_truth

        device = next(model.parameters()).device
        predictor = Predictor(model, device=str(device))
        results = []
        try:
            for index in range(self.frames):
                frame = self.dataset.load_frame(index)
                detections = predictor.predict(frame.rgb, frame.depth_m, frame.intrinsics)
                results.append(detections_to_result(detections, frame_ground_truth(self.dataset, index, frame),
                                                    image_id=index, image_path=frame.frame_id))
        finally:
            model.train()
        mean = evaluate(results, protocol=self.protocol).metrics()["mean"]
        return {key: mean[key] for key in VAL_METRICS}
