"""Training configuration: data sources, the staged schedule, optimiser and bookkeeping.

Kept free of torch. A config is built from a preset (``paper``, ``cpu`` or ``cpu-pretrained``, named
after the model presets they train), then updated by a JSON or TOML file and by command-line options.

The staged schedule (the public 2019 code, ``paper``): ``heads`` 100K steps at 1e-3 (ResNet body
frozen), ``res4+`` 30K at 1e-4 (ResNet stages 4 and 5 plus everything after them), ``all`` 270K at
1e-5. Freezing the body only makes sense with pretrained weights; the ``cpu`` preset trains from
scratch, so its shortened schedule trains ``all`` layers; ``cpu-pretrained`` starts from the ImageNet
body a package ships (its first levels frozen by the model preset) at half the ``cpu`` rate.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import DataError

SOURCE_KINDS = ("camera", "real", "coco")
"""Source kinds: CAMERA-style synthetic, REAL captures, COCO-style (masks only, no NOCS loss)."""

DEFAULT_KIND_WEIGHTS = {"camera": 3.0, "real": 1.0, "coco": 1.0}
"""The paper's sampling ratio CAMERA:REAL:COCO = 3:1:1 (over the kinds that are given)."""

LAYER_GROUPS = ("heads", "res4+", "all")


@dataclass(frozen=True)
class SourceSpec:
    """One training dataset.

    Attributes:
        path: anything ``open_nocs_dataset`` opens.
        kind: ``camera``, ``real`` or ``coco`` (decides the default weight; ``coco`` = no NOCS).
        weight: sampling weight of this source; None = its kind's default share (3:1:1, split
            between the sources of a kind by their frame counts).
        nocs: train the NOCS head on it (False for COCO-style masks-only data).
    """

    path: str
    kind: str = "camera"
    weight: float | None = None
    nocs: bool = True

    def __post_init__(self) -> None:
        if self.kind not in SOURCE_KINDS:
            raise ValueError(f"source kind must be one of {SOURCE_KINDS}, got {self.kind!r}")
        if self.weight is not None and not self.weight > 0:
            raise ValueError(f"source weight must be positive, got {self.weight}")


@dataclass(frozen=True)
class Stage:
    """A stage of the schedule: which layers train, at which learning rate, for how many steps."""

    layers: str
    lr: float
    steps: int

    def __post_init__(self) -> None:
        if self.layers not in LAYER_GROUPS:
            raise ValueError(f"stage layers must be one of {LAYER_GROUPS}, got {self.layers!r}")
        if not self.lr > 0 or self.steps < 1:
            raise ValueError(f"a stage needs lr > 0 and steps >= 1, got lr={self.lr}, steps={self.steps}")


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a training run (saved in every checkpoint).

    Attributes:
        preset: the model preset trained (``paper`` or ``cpu``).
        model_overrides: ``ModelConfig`` fields changed from the preset.
        sources: the training datasets.
        val: a validation dataset (predict + evaluate), or None.
        val_frames: frames of ``val`` used per validation (the first ones).
        val_every: steps between validations (0 = only at the end).
        val_protocol: evaluation protocol of the validation.
        stages: the schedule, in order.
        batch_size: images per step (per process under DDP).
        momentum, weight_decay, grad_clip: SGD settings (the paper: 0.9, 1e-4, 5).
        warmup_steps: linear LR warm-up at the start (0 = none, the paper).
        gamma_range, gain_range: colour augmentation ranges (the paper: [0.8, 1] each).
        rotation_deg: in-plane rotation augmentation, +- degrees (the paper: 5).
        photometric: also the camera-like colour augmentation (``augment.photometric_augment``:
            white balance, exposure, blur, noise, JPEG); on in the ``cpu`` preset, off in the
            paper's and in configs saved before it existed.
        init_weights: weights to start from (a NOCS Studio checkpoint, or torchvision's Mask R-CNN
            or ResNet files; see ``init_weights``), None = random initialisation.
        seed: decides the weights' initialisation, the sampled frames and the augmentation.
        checkpoint_every: steps between checkpoints.
        log_every: steps between log lines.
        workers: data loader processes (0 = load in the training process).
    """

    preset: str = "cpu"
    model_overrides: dict = field(default_factory=dict)
    sources: tuple[SourceSpec, ...] = ()
    val: str | None = None
    val_frames: int = 50
    val_every: int = 1000
    val_protocol: str = "exact"
    stages: tuple[Stage, ...] = ()
    batch_size: int = 2
    momentum: float = 0.9
    weight_decay: float = 1e-4
    grad_clip: float = 5.0
    warmup_steps: int = 0
    gamma_range: tuple[float, float] = (0.8, 1.0)
    gain_range: tuple[float, float] = (0.8, 1.0)
    rotation_deg: float = 5.0
    photometric: bool = False
    init_weights: str | None = None
    seed: int = 0
    checkpoint_every: int = 500
    log_every: int = 10
    workers: int = 0

    def __post_init__(self) -> None:
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {self.batch_size}")
        if self.checkpoint_every < 1 or self.log_every < 1 or self.val_every < 0:
            raise ValueError("checkpoint_every and log_every must be >= 1, val_every >= 0")
        if not self.stages:
            raise ValueError("the schedule needs at least one stage")

    @property
    def total_steps(self) -> int:
        return sum(stage.steps for stage in self.stages)

    def replace(self, **changes) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain data (for JSON and for checkpoints loaded with ``weights_only=True``)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict, *, base: TrainConfig | None = None) -> TrainConfig:
        """A config from plain data, over ``base`` (a preset) when given; ValueError on bad fields."""
        if not isinstance(data, dict):
            raise ValueError(f"a training config must be a table / object, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown training config fields: {', '.join(unknown)}")
        values = dict(data)
        if "sources" in values:
            values["sources"] = tuple(_as(SourceSpec, s) for s in values["sources"])
        if "stages" in values:
            values["stages"] = tuple(_as(Stage, s) for s in values["stages"])
        for name in ("gamma_range", "gain_range"):
            if name in values:
                values[name] = tuple(float(v) for v in values[name])
        try:
            return dataclasses.replace(base, **values) if base is not None else cls(**values)
        except TypeError as exc:
            raise ValueError(str(exc)) from None


def _as(cls, value):
    """``value`` as a ``cls`` record: already one, a dict of its fields, or (a source) a path."""
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        try:
            return cls(**value)
        except TypeError as exc:
            raise ValueError(f"{cls.__name__}: {exc}") from None
    if cls is SourceSpec and isinstance(value, str):
        return SourceSpec(value)
    raise ValueError(f"expected a {cls.__name__} table, got {value!r}")


TRAIN_PRESETS: dict[str, TrainConfig] = {
    "paper": TrainConfig(
        preset="paper",
        stages=(Stage("heads", 1e-3, 100_000), Stage("res4+", 1e-4, 30_000), Stage("all", 1e-5, 270_000)),
        checkpoint_every=5000,
        val_every=10_000,
        log_every=50,
    ),
    "cpu": TrainConfig(
        preset="cpu",
        stages=(Stage("all", 2e-2, 20_000), Stage("all", 2e-3, 5_000)),
        warmup_steps=200,
        photometric=True,
        checkpoint_every=250,
        val_every=1000,
        val_frames=30,
    ),
    # The ImageNet body starts trained (its frozen BatchNorm and first levels stay as loaded): half
    # the cpu preset's rate, and fewer steps before the drop.
    "cpu-pretrained": TrainConfig(
        preset="cpu-pretrained",
        stages=(Stage("all", 1e-2, 8_000), Stage("all", 1e-3, 2_000)),
        warmup_steps=200,
        photometric=True,
        checkpoint_every=250,
        val_every=1000,
        val_frames=30,
    ),
}
"""Schedules per model preset (see the module docstring)."""


def load_config_file(path: str | os.PathLike) -> dict:
    """The plain data of a JSON (``.json``) or TOML (any other suffix) training config file.

    Raises:
        DataError: missing or unparsable file.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "no such config file")
    try:
        text = path.read_text(encoding="utf-8")
        if path.suffix.lower() == ".json":
            return json.loads(text)
        import tomllib

        return tomllib.loads(text)
    except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError and TOMLDecodeError are ValueErrors
        raise DataError(path, f"not a valid {'JSON' if path.suffix.lower() == '.json' else 'TOML'} file: {exc}") from None


def train_config(preset: str = "cpu", *, file: str | os.PathLike | None = None, **changes) -> TrainConfig:
    """The preset's config, updated by a config file's fields and then by ``changes``.

    Raises:
        DataError: a bad config file (named); ValueError: an unknown preset or a bad value.
    """
    if preset not in TRAIN_PRESETS:
        raise ValueError(f"unknown training preset {preset!r} (choose from {', '.join(TRAIN_PRESETS)})")
    config = TRAIN_PRESETS[preset]
    if file is not None:
        data = load_config_file(file)
        if data.get("preset", preset) != preset and "preset" in data:
            config = TRAIN_PRESETS.get(data["preset"], config)
        try:
            config = TrainConfig.from_dict(data, base=config)
        except ValueError as exc:
            raise DataError(file, str(exc)) from None
    return TrainConfig.from_dict(changes, base=config) if changes else config
