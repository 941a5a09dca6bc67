"""Cans: a lathe cylinder with a domed bottom, rolled rims and a recessed lid (+y)."""

from __future__ import annotations

import numpy as np

from .parts import Part, lathe

HEIGHT_RANGE_M = (0.07, 0.17)


def build_can(rng: np.random.Generator) -> list[Part]:
    """A can standing on y = 0; drinks cans have a necked top, food cans beaded walls and rims.

    The straight wall is the part ``"label"`` (printed), the rest ``"metal"``.
    """
    height = rng.uniform(*HEIGHT_RANGE_M)
    drinks = height > 0.105 and rng.random() < 0.7
    radius = rng.uniform(0.026, 0.036) if drinks else rng.uniform(0.03, 0.052)
    rim = rng.uniform(0.0012, 0.0025)
    dome = rng.uniform(0.003, 0.009)
    points: list[list[float]] = [[0.0, dome]]
    names: list[str] = []

    def to(r: float, y: float, name: str = "metal") -> None:
        points.append([r, y])
        names.append(name)

    to(radius * 0.75, 0.0015)
    to(radius * 0.85, 0.0)
    if drinks:
        neck = rng.uniform(0.08, 0.16) * radius
        lid_radius = radius - neck
        to(radius, 0.008)
        to(radius, height - rng.uniform(0.008, 0.016), "label")
        to(lid_radius + neck * 0.3, height - 0.003)
        to(lid_radius, height - 0.0025)
        to(lid_radius, height)
        to(lid_radius - rim, height)
        to(lid_radius - rim, height - 0.004)
        to(0.0, height - 0.004)
    else:
        wall = radius - rim * 0.6
        to(radius, 0.0)
        to(radius, rim * 2.0)
        to(wall, rim * 3.0)
        beads = int(rng.integers(0, 4))
        for y in np.linspace(0.25, 0.75, beads) * height:  # rolled grooves that stiffen food cans
            to(wall, y - 0.002, "label")
            to(wall - 0.0012, y, "label")
            to(wall, y + 0.002, "label")
        to(wall, height - rim * 3.0, "label")
        to(radius, height - rim * 2.0)
        to(radius, height)
        to(radius - rim * 1.5, height)
        to(radius - rim * 1.5, height - 0.005)
        to(0.0, height - 0.005)
    return [lathe(np.array(points), names, sections=48)]
