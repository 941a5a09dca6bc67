"""Normalisation layers by name, as the factories torchvision's builders take (``norm_layer``)."""

from __future__ import annotations

import math
from collections.abc import Callable

from torch import nn

GROUP_NORM_GROUPS = 32
"""Groups of GroupNorm (Wu & He 2018's default); fewer when the channel count is not divisible."""


def group_norm(channels: int) -> nn.GroupNorm:
    """GroupNorm with up to 32 groups that divide ``channels``."""
    return nn.GroupNorm(math.gcd(GROUP_NORM_GROUPS, channels), channels)


def norm_factory(kind: str) -> Callable[[int], nn.Module] | None:
    """The layer factory for ``kind`` (``batch``, ``group``), or None for ``none``.

    Raises:
        ValueError: for an unknown kind.
    """
    if kind == "batch":
        return nn.BatchNorm2d
    if kind == "group":
        return group_norm
    if kind == "none":
        return None
    raise ValueError(f"unknown normalisation {kind!r} (choose batch, group or none)")
