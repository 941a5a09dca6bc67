"""Laptops: a base with an inset keyboard and a lid opened about a hinge along x at the back (-z)."""

from __future__ import annotations

import numpy as np

from .parts import Part, box, cylinder_x, oriented_box

WIDTH_RANGE_M = (0.28, 0.40)
HINGE_ANGLE_RANGE_DEG = (70.0, 140.0)
"""Angle between the base and the lid (90: the lid stands upright)."""


def build_laptop(rng: np.random.Generator, *, hinge_angle_deg: float | None = None) -> list[Part]:
    """An open laptop on y = 0: keyboard front edge towards +z, hinge along x at the back.

    Args:
        rng: the instance's random stream.
        hinge_angle_deg: the lid angle; drawn from ``HINGE_ANGLE_RANGE_DEG`` when None.
    """
    width = rng.uniform(*WIDTH_RANGE_M)
    depth = width * rng.uniform(0.64, 0.72)
    base_thickness = rng.uniform(0.012, 0.024)
    lid_thickness = rng.uniform(0.005, 0.009)
    angle = np.radians(hinge_angle_deg if hinge_angle_deg is not None else rng.uniform(*HINGE_ANGLE_RANGE_DEG))
    inset = rng.uniform(0.001, 0.0025)
    half_w, half_d = width / 2.0, depth / 2.0

    # The keyboard sits in a recess: a lower slab, a frame around the recess, and the key field.
    keyboard_half_w = half_w * rng.uniform(0.82, 0.9)
    keyboard_back = -half_d + depth * rng.uniform(0.07, 0.12)
    keyboard_front = keyboard_back + depth * rng.uniform(0.36, 0.44)
    floor_y = base_thickness - inset
    parts = [
        box([-half_w, 0.0, -half_d], [half_w, floor_y, half_d], "base"),
        box([-half_w, floor_y - 0.001, keyboard_front], [half_w, base_thickness, half_d], "base"),
        box([-half_w, floor_y - 0.001, -half_d], [half_w, base_thickness, keyboard_back], "base"),
        box([-half_w, floor_y - 0.001, keyboard_back - 0.001], [-keyboard_half_w, base_thickness, keyboard_front + 0.001], "base"),
        box([keyboard_half_w, floor_y - 0.001, keyboard_back - 0.001], [half_w, base_thickness, keyboard_front + 0.001], "base"),
        # the key field just above the recess floor (never coplanar with it: no ray ties)
        box([-keyboard_half_w + 0.0005, floor_y - 0.001, keyboard_back + 0.0005], [keyboard_half_w - 0.0005, floor_y + 0.0004, keyboard_front - 0.0005], "keyboard"),
    ]
    touchpad_half_w = width * rng.uniform(0.09, 0.14)
    touchpad_front = half_d - depth * rng.uniform(0.05, 0.09)
    touchpad_back = max(keyboard_front + 0.01, touchpad_front - depth * rng.uniform(0.18, 0.27))
    parts.append(box([-touchpad_half_w, base_thickness - 0.001, touchpad_back], [touchpad_half_w, base_thickness + 0.0003, touchpad_front], "touchpad"))

    # Lid: along u from the hinge, its screen side facing w (towards the keyboard when open).
    u = np.array([0.0, np.sin(angle), np.cos(angle)])
    w = np.array([0.0, -np.cos(angle), np.sin(angle)])
    hinge = np.array([0.0, base_thickness, -half_d + lid_thickness])
    lid_length = depth * rng.uniform(0.97, 1.0)
    axes = np.stack([[1.0, 0.0, 0.0], u, w], axis=1)
    parts.append(oriented_box(hinge + u * lid_length / 2 - w * lid_thickness / 2, axes, [width, lid_length, lid_thickness], "lid"))
    bezel = rng.uniform(0.006, 0.016)
    screen_length = lid_length - 2 * bezel - rng.uniform(0.0, 0.012)
    parts.append(oriented_box(
        hinge + u * (bezel + screen_length / 2) + w * 0.0002,
        axes, [width - 2 * bezel, screen_length, 0.0012], "screen",
    ))
    hinge_radius = min(base_thickness, lid_thickness * 1.6) * 0.5
    parts.append(cylinder_x(hinge - w * lid_thickness / 2 - [0.0, hinge_radius * 0.3, 0.0], hinge_radius, width * rng.uniform(0.5, 0.8), "hinge"))
    return parts
