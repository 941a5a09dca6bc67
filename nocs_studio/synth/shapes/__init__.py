"""Procedural object models of the six NOCS categories and distractors, canonicalised to NOCS."""

from __future__ import annotations

from .catalog import (
    CATEGORY_BUILDERS,
    DIAGONAL_RANGES_M,
    SPLITS,
    instance_ids,
    make_shape,
    nth_instance_id,
    split_of,
)
from .distractors import DISTRACTOR_KINDS
from .instance import ShapeInstance, canonicalise
from .parts import Part

__all__ = [
    "CATEGORY_BUILDERS",
    "DIAGONAL_RANGES_M",
    "DISTRACTOR_KINDS",
    "SPLITS",
    "Part",
    "ShapeInstance",
    "canonicalise",
    "instance_ids",
    "make_shape",
    "nth_instance_id",
    "split_of",
]
