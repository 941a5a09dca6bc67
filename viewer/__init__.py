"""NOCS Studio's browser viewer (viser): inspect RGB-D data, ground truth and detections frame by frame.

Only this package imports viser. Public names:

- ``App``: the viewer of one frame source; ``run_viewer``: open a path and serve until Ctrl-C;
- ``open_source`` / ``FrameSource``: NOCS layouts or a generic RGB-D folder, detected automatically;
- ``ResultsPredictions`` / ``ModelPredictions`` / ``PredictionSource``: where detections come from
  (results pickles; a checkpoint run in a background thread, cached per frame).
"""

from __future__ import annotations

from .model_predictions import ModelPredictions, find_checkpoints
from .predictions import FramePredictions, PredictedObject, PredictionSource, ResultsPredictions
from nocs_studio.io.sources import FrameSource, NocsDatasetSource, open_source

__all__ = [
    "App",
    "FramePredictions",
    "FrameSource",
    "ModelPredictions",
    "NocsDatasetSource",
    "PredictedObject",
    "PredictionSource",
    "ResultsPredictions",
    "find_checkpoints",
    "open_source",
    "run_viewer",
]


def __getattr__(name: str):
    # viser loads only when the app is needed, so the data side imports fast.
    if name == "App":
        from .app import App

        return App
    if name == "run_viewer":
        from .serve import run_viewer

        return run_viewer
    raise AttributeError(name)
