"""Model checkpoints: one file with the weights, the model config and the class names.

The file is ``torch.save`` of a plain dict (strings, numbers, tuples, tensors), so it loads with
``torch.load(weights_only=True)``, which never runs code from the file. It is written atomically
(temp file, fsync, rename): a run killed while saving leaves the previous checkpoint intact.

Layout (``CHECKPOINT_FORMAT``, version 1)::

    {"format": "nocs-studio-model", "version": 1, "config": ModelConfig.to_dict(),
     "class_names": [...], "state_dict": {name: tensor}, "extra": {...}}

``extra`` is free for the caller (e.g. the training step), restricted to the same plain types.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import torch

from ..errors import DataError
from ..io.atomic import atomic_write_bytes
from .config import ModelConfig
from .nocs_rcnn import NocsRCNN, build_model

CHECKPOINT_FORMAT = "nocs-studio-model"
CHECKPOINT_VERSION = 1


@dataclass(frozen=True)
class LoadedCheckpoint:
    """A checkpoint read back.

    Attributes:
        model: the model with the checkpoint's weights, in eval mode.
        config: its config.
        class_names: class names by id (0 = background).
        extra: the caller's extra data saved with it.
    """

    model: NocsRCNN
    config: ModelConfig
    class_names: tuple[str, ...]
    extra: dict = field(default_factory=dict)


def save_checkpoint(path: str | os.PathLike, model: NocsRCNN, *, extra: dict | None = None) -> None:
    """Write ``model``'s weights, config and class names to ``path`` atomically.

    Args:
        path: the checkpoint file (folders are created).
        model: a model made by ``build_model`` (it carries ``model.config``).
        extra: optional plain data stored alongside (numbers, strings, lists, dicts, tensors).

    Raises:
        ValueError: if the model has no config.
    """
    config = getattr(model, "config", None)
    if not isinstance(config, ModelConfig):
        raise ValueError("the model has no ModelConfig (build it with build_model)")
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "config": config.to_dict(),
        "class_names": list(config.class_names),
        "state_dict": {name: tensor.detach().cpu() for name, tensor in model.state_dict().items()},
        "extra": dict(extra or {}),
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def read_checkpoint(path: str | os.PathLike, *, map_location: str | torch.device = "cpu") -> dict:
    """The checkpoint's dict, checked for format, version and a valid config (no model is built).

    The returned ``config`` entry is a ``ModelConfig``.

    Raises:
        DataError: if the file is missing, unreadable, corrupt or not a NOCS Studio checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "no such checkpoint file")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt files (zip, pickle, EOF, runtime)
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DataError(path, f"not a readable model checkpoint (corrupt, truncated or unsafe): {reason}") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise DataError(path, "not a NOCS Studio model checkpoint", field="format")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise DataError(path, f"unsupported checkpoint version {payload.get('version')!r} "
                              f"(this build reads {CHECKPOINT_VERSION})", field="version")
    try:
        config = ModelConfig.from_dict(payload.get("config"))
    except ValueError as exc:
        raise DataError(path, f"invalid model config: {exc}", field="config") from None
    if tuple(payload.get("class_names") or ()) != config.class_names:
        raise DataError(path, "class names do not match the model config", field="class_names")
    if not isinstance(payload.get("state_dict"), dict):
        raise DataError(path, "no weights", field="state_dict")
    if not isinstance(payload.get("extra", {}), dict):
        raise DataError(path, "must be a dict", field="extra")
    return {**payload, "config": config}


def load_weights_into(model: NocsRCNN, path: str | os.PathLike, *, map_location: str | torch.device = "cpu") -> dict:
    """Load a checkpoint's weights into an existing ``model`` (e.g. to resume or fine-tune).

    The checkpoint must come from the model's preset and its weights must fit the model; settings
    that do not change the weights (score threshold, decoding, ...) stay the model's own.

    Returns:
        The checkpoint's ``extra`` dict.

    Raises:
        DataError: if the checkpoint is unreadable, from a different preset, or its weights do not
            fit the model.
    """
    payload = read_checkpoint(path, map_location=map_location)
    config: ModelConfig = payload["config"]
    own = getattr(model, "config", None)
    if isinstance(own, ModelConfig) and own.preset != config.preset:
        problem = f"checkpoint is for the {config.preset!r} preset, the model is {own.preset!r}"
        raise DataError(path, problem, field="config.preset")
    _load_state(model, payload["state_dict"], path)
    return payload["extra"]


def load_checkpoint(
    path: str | os.PathLike,
    *,
    preset: str | None = None,
    map_location: str | torch.device = "cpu",
) -> LoadedCheckpoint:
    """Build the model a checkpoint describes and load its weights (eval mode).

    Args:
        path: the checkpoint file.
        preset: if given, the preset the checkpoint must have been made with.
        map_location: device for the weights.

    Raises:
        DataError: if the file is unreadable, from another preset, or its weights do not fit its
            config.
    """
    payload = read_checkpoint(path, map_location=map_location)
    config: ModelConfig = payload["config"]
    if preset is not None and config.preset != preset:
        raise DataError(path, f"checkpoint is for the {config.preset!r} preset, expected {preset!r}",
                        field="config.preset")
    model = build_model(config)
    _load_state(model, payload["state_dict"], path)
    model.to(map_location)
    model.eval()
    return LoadedCheckpoint(model=model, config=config, class_names=config.class_names, extra=payload["extra"])


def _load_state(model: NocsRCNN, state_dict: dict, path) -> None:
    own = model.state_dict()
    missing = sorted(set(own) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(own))
    wrong_shape = sorted(
        k for k in set(own) & set(state_dict)
        if not isinstance(state_dict[k], torch.Tensor) or state_dict[k].shape != own[k].shape
    )
    if missing or unexpected or wrong_shape:
        parts = []
        for label, names in (("missing", missing), ("unexpected", unexpected), ("wrong shape", wrong_shape)):
            if names:
                parts.append(f"{len(names)} {label} (e.g. {names[0]})")
        raise DataError(path, "weights do not fit the model config: " + "; ".join(parts), field="state_dict")
    model.load_state_dict(state_dict)
