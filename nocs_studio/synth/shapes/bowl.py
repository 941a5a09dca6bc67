"""Bowls: a lathe shell (outer wall, rounded rim, inner wall) on a foot ring, opening at +y."""

from __future__ import annotations

import numpy as np

from .parts import Part, lathe

DIAMETER_RANGE_M = (0.11, 0.26)


def _offset_inwards(points: np.ndarray, distance: float) -> np.ndarray:
    """Offset an upward (r, y) polyline by ``distance`` to its inner side (towards the axis / up)."""
    tangent = np.gradient(points, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    inward = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)  # the tangent turned +90 deg
    return points + distance * inward


def build_bowl(rng: np.random.Generator) -> list[Part]:
    """A bowl standing on its foot ring at y = 0, rim at the top; sizes in metres."""
    rim_radius = rng.uniform(*DIAMETER_RANGE_M) / 2.0
    height = 2.0 * rim_radius * rng.uniform(0.3, 0.5)
    wall = rng.uniform(0.003, 0.007)
    foot_radius = rim_radius * rng.uniform(0.35, 0.55)
    foot_height = rng.uniform(0.004, 0.011)
    foot_width = rng.uniform(0.003, 0.006)
    flare = rng.uniform(1.4, 3.0)  # 1: conical, larger: rounder, steeper near the rim

    s = np.linspace(0.0, 1.0, 14)
    outer = np.stack([
        foot_radius + (rim_radius - foot_radius) * (1.0 - (1.0 - s) ** flare),
        foot_height + (height - foot_height) * s,
    ], axis=1)
    inner = _offset_inwards(outer, wall)[::-1]
    inner[0, 1] = min(inner[0, 1], height)  # the inner rim edge never rises above the outer one
    rim = [[rim_radius - wall / 2.0 + wall / 2.0 * np.cos(a), height + wall / 2.0 * np.sin(a)] for a in np.linspace(0.3, np.pi - 0.3, 5)]
    recess = foot_height * rng.uniform(0.3, 0.7)
    profile = [[0.0, recess], [foot_radius - foot_width, recess], [foot_radius - foot_width, 0.0], [foot_radius, 0.0]]
    profile += outer.tolist() + rim + inner.tolist()
    profile += [[0.0, inner[-1, 1]]]
    profile = np.array(profile)
    profile[-1, 1] = profile[-2, 1] = max(profile[-2, 1], foot_height + wall)  # a flat inner floor
    return [lathe(profile, "body", sections=56)]
