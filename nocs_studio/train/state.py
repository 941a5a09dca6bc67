"""Training checkpoints: a model checkpoint whose ``extra`` holds everything a resume needs.

``extra["training"]``: the step, the training config, the optimizer state, the RNG states (as
tensors), the schedule position and the data sampler state (samples drawn; the samples themselves
are a function of the seed and their index, see ``data``). All plain data and tensors, so the file
loads with ``torch.load(weights_only=True)``, and ``Predictor.load`` reads it as a model.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch

from ..errors import DataError
from ..model.checkpoint import load_checkpoint, save_checkpoint
from .config import TrainConfig

CHECKPOINT_NAME = "checkpoint.pt"
MODEL_NAME = "model.pt"


def rng_states() -> dict:
    """The torch RNG states (CPU and every CUDA device) as uint8 tensors."""
    states = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        states["cuda"] = list(torch.cuda.get_rng_state_all())
    return states


def restore_rng_states(states: dict) -> None:
    torch.set_rng_state(states["torch"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])


def save_training_checkpoint(path: str | os.PathLike, model, optimizer, *, step: int, config: TrainConfig,
                             samples_drawn: int, world_size: int) -> None:
    """Write model + optimizer + RNG + schedule + sampler state atomically (``step`` steps done)."""
    training = {
        "step": int(step),
        "config": config.to_dict(),
        "optimizer": optimizer.state_dict(),
        "rng": rng_states(),
        "scheduler": {"step": int(step)},
        "sampler": {"samples_drawn": int(samples_drawn), "seed": int(config.seed), "world_size": int(world_size)},
    }
    save_checkpoint(path, model, extra={"training": training})


def export_model(path: str | os.PathLike, model, *, step: int, config: TrainConfig) -> None:
    """Write the weights alone (no optimizer state: half the size), with the step and config."""
    save_checkpoint(path, model, extra={"step": int(step), "train_config": config.to_dict()})


@dataclass(frozen=True)
class TrainingState:
    """A training checkpoint read back (the model is on the CPU)."""

    model: torch.nn.Module
    step: int
    config: TrainConfig
    optimizer_state: dict
    rng: dict
    samples_drawn: int
    world_size: int


def load_training_checkpoint(path: str | os.PathLike) -> TrainingState:
    """Read a training checkpoint for ``--resume``.

    Raises:
        DataError: unreadable file, or a model checkpoint without training state.
    """
    loaded = load_checkpoint(path)
    training = loaded.extra.get("training")
    if not isinstance(training, dict):
        raise DataError(path, "a model checkpoint without training state: cannot resume from it", field="extra.training")
    try:
        config = TrainConfig.from_dict(training["config"])
        return TrainingState(
            model=loaded.model, step=int(training["step"]), config=config, optimizer_state=training["optimizer"],
            rng=training["rng"], samples_drawn=int(training["sampler"]["samples_drawn"]),
            world_size=int(training["sampler"].get("world_size", 1)),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(path, f"invalid training state: {exc}", field="extra.training") from None
