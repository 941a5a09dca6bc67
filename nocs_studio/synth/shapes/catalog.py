"""The shape catalogue: which generator builds a (class, instance id), and the id splits.

An instance id fully decides a shape (its random stream is seeded by the id), like a model id in
ShapeNet; the seed of a dataset only decides which ids appear in it. Ids are dealt to the splits
in a fixed pattern of ten (0-7 train, 8 val, 9 test), so the splits are disjoint and unbounded.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np

from ...categories import BOTTLE, BOWL, CAMERA, CAN, CLASS_NAMES, LAPTOP, MUG
from .bottle import build_bottle
from .bowl import build_bowl
from .camera import build_camera
from .can import build_can
from .distractors import DISTRACTOR_BUILDERS, DISTRACTOR_KINDS
from .instance import ShapeInstance, canonicalise
from .laptop import build_laptop
from .mug import build_mug
from .parts import Part

SHAPE_STREAM = 20190601
"""Seeds every shape's random stream; changing it changes every generated model."""

SPLITS = ("train", "val", "test")
_SPLIT_PATTERN = ("train",) * 8 + ("val", "test")

CATEGORY_BUILDERS: dict[int, Callable[[np.random.Generator], list[Part]]] = {
    BOTTLE: build_bottle,
    BOWL: build_bowl,
    CAMERA: build_camera,
    CAN: build_can,
    LAPTOP: build_laptop,
    MUG: build_mug,
}

DIAGONAL_RANGES_M: dict[int, tuple[float, float]] = {
    BOTTLE: (0.165, 0.375),
    BOWL: (0.155, 0.395),
    CAMERA: (0.11, 0.31),
    CAN: (0.105, 0.23),
    LAPTOP: (0.37, 0.70),
    MUG: (0.135, 0.225),
    0: (0.08, 0.70),
}
"""Bounding-box diagonal (the pose scale) of every generated instance, per class (0: distractors,
up to a monitor or a robot arm)."""


def split_of(instance_id: int) -> str:
    """The split an instance id belongs to (``train``, ``val`` or ``test``)."""
    if instance_id < 0:
        raise ValueError(f"instance ids are >= 0, got {instance_id}")
    return _SPLIT_PATTERN[instance_id % len(_SPLIT_PATTERN)]


def instance_ids(split: str, count: int, *, start: int = 0) -> list[int]:
    """The first ``count`` instance ids of ``split`` that are >= ``start``, in increasing order."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r} (choose from {', '.join(SPLITS)})")
    slots = [i for i, s in enumerate(_SPLIT_PATTERN) if s == split]
    ids: list[int] = []
    block = start // len(_SPLIT_PATTERN)
    while len(ids) < count:
        ids.extend(i for i in (block * len(_SPLIT_PATTERN) + s for s in slots) if i >= start)
        block += 1
    return ids[:count]


def nth_instance_id(split: str, n: int) -> int:
    """The ``n``-th (0-based) instance id of ``split``: ``instance_ids(split, n + 1)[-1]`` in O(1)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r} (choose from {', '.join(SPLITS)})")
    slots = [i for i, s in enumerate(_SPLIT_PATTERN) if s == split]
    return (n // len(slots)) * len(_SPLIT_PATTERN) + slots[n % len(slots)]


@lru_cache(maxsize=1400)
def make_shape(class_id: int, instance_id: int, **build_options) -> ShapeInstance:
    """The instance ``instance_id`` of class ``class_id`` (0: a distractor of a random kind).

    Deterministic: the same arguments give identical vertices on every call and machine.
    Results are cached; treat the returned mesh as read-only. ``build_options`` go to the class's
    builder (e.g. ``hinge_angle_deg`` for a laptop: the instance with its lid at that angle); a
    distractor takes ``kinds``, the kinds to draw from (default ``DISTRACTOR_KINDS``).
    """
    class_id = int(class_id)
    instance_id = int(instance_id)
    split = split_of(instance_id)
    rng = np.random.default_rng([SHAPE_STREAM, class_id, instance_id])
    if class_id == 0:
        kinds = build_options.get("kinds", DISTRACTOR_KINDS)
        name = kinds[int(rng.integers(len(kinds)))]
        parts = DISTRACTOR_BUILDERS[name](rng)
    elif class_id in CATEGORY_BUILDERS:
        name = CLASS_NAMES[class_id]
        parts = CATEGORY_BUILDERS[class_id](rng, **build_options)
    else:
        raise ValueError(f"unknown class id {class_id}")
    return canonicalise(parts, class_id=class_id, instance_id=instance_id, name=name, split=split)
