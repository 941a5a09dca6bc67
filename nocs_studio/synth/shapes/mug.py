"""Mugs: a lathe shell (open at +y) plus a handle swept in the x-y plane towards +x."""

from __future__ import annotations

import numpy as np

from .parts import Part, lathe, tube

HEIGHT_RANGE_M = (0.075, 0.125)


def build_mug(rng: np.random.Generator) -> list[Part]:
    """A mug standing on y = 0 with its handle at +x; sizes in metres.

    The handle's ends stop inside the wall (between its inner and outer surface) so that the
    overlapping parts show no seam and the cavity stays clean.
    """
    height = rng.uniform(*HEIGHT_RANGE_M)
    top_radius = rng.uniform(0.036, 0.05)
    bottom_radius = top_radius * rng.uniform(0.8, 1.0)  # straight to conical
    wall = rng.uniform(0.0035, 0.0065)
    floor = rng.uniform(0.006, 0.011)
    recess = rng.uniform(0.0, 0.003)

    def outer_radius(y: float | np.ndarray) -> float | np.ndarray:
        return bottom_radius + (top_radius - bottom_radius) * np.asarray(y) / height

    bevel = rng.uniform(0.002, 0.005)
    profile = [[0.0, recess], [bottom_radius - bevel * 1.5, recess], [bottom_radius - bevel * 0.4, 0.0]]
    profile += [[float(outer_radius(bevel)), bevel]]
    for y in np.linspace(bevel, height, 8)[1:]:
        profile.append([float(outer_radius(y)), y])
    profile += [[float(outer_radius(height)) - wall / 2 + wall / 2 * np.cos(a), height + wall / 2 * np.sin(a)] for a in np.linspace(0.4, np.pi - 0.4, 4)]
    for y in np.linspace(height, floor, 6):
        profile.append([float(outer_radius(y)) - wall, y])
    profile += [[0.0, floor]]
    body = lathe(np.array(profile), "body", sections=56)

    y_top = height * rng.uniform(0.72, 0.88)
    y_bottom = height * rng.uniform(0.12, 0.35)
    reach = rng.uniform(0.018, 0.036)
    squareness = rng.uniform(2.0, 4.0)  # superellipse exponent: 2 round, 4 nearly a D
    half_widths = (rng.uniform(0.004, 0.0075), rng.uniform(0.005, 0.009))
    phi = np.linspace(np.pi / 2, -np.pi / 2, 28)
    sx = np.abs(np.cos(phi)) ** (2.0 / squareness)
    sy = np.sign(np.sin(phi)) * np.abs(np.sin(phi)) ** (2.0 / squareness)
    y = (y_top + y_bottom) / 2.0 + (y_top - y_bottom) / 2.0 * sy
    x_attach = outer_radius(y) - wall / 2.0  # mid-wall at each height: the ends sit in the wall
    path = np.stack([x_attach + (reach + wall / 2.0) * sx, y, np.zeros_like(y)], axis=1)
    handle = tube(path, half_widths, "handle")
    return [body, handle]
