"""Training the NOCS R-CNN: configs and presets, mixed data sources, augmentation, schedule, loop.

Modules (torch is imported by ``data``, ``state`` and ``loop`` only):

- ``config``: ``TrainConfig``, ``SourceSpec``, ``Stage``, ``TRAIN_PRESETS``, ``train_config``;
- ``augment``: the paper's gamma / gain / rotation augmentation;
- ``data``: ``MixedSources`` (samples by index over weighted sources), ``StepSampler``;
- ``schedule``: the staged schedule (``heads`` / ``res4+`` / ``all``);
- ``state``: training checkpoints (resume) and the exported weights;
- ``validate``: periodic validation mAP;
- ``loop``: ``train`` (single process or DDP under ``torchrun``);
- ``curves``: the learning-curve plot from the JSONL log.
"""

from __future__ import annotations

from .config import TRAIN_PRESETS, SourceSpec, Stage, TrainConfig, train_config

__all__ = ["TRAIN_PRESETS", "SourceSpec", "Stage", "TrainConfig", "train_config"]
