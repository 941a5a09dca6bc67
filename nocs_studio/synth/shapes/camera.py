"""Cameras: a body with a lens barrel towards +z, a hand grip, a viewfinder and controls on top.

The grip is on the camera's right-hand side as its user holds it (looking along +z with y up,
that is -x).
"""

from __future__ import annotations

import numpy as np

from .parts import Y_TO_Z, Part, box, cylinder_y, lathe

STYLES = ("dslr", "mirrorless", "compact")

_STYLE_SIZES_M = {
    # body width, height, depth; lens radius, length
    "dslr": ((0.125, 0.15), (0.09, 0.11), (0.06, 0.08), (0.03, 0.04), (0.04, 0.13)),
    "mirrorless": ((0.11, 0.135), (0.065, 0.085), (0.04, 0.06), (0.025, 0.034), (0.03, 0.09)),
    "compact": ((0.09, 0.115), (0.055, 0.068), (0.022, 0.04), (0.016, 0.024), (0.01, 0.03)),
}


def _lens(rng: np.random.Generator, radius: float, length: float) -> Part:
    """A lens barrel along +y from y = -5 mm (inside the body) to ``length``, glass recessed in front."""
    mount = radius * rng.uniform(1.03, 1.1)
    focus = radius * rng.uniform(1.02, 1.07)
    front = radius * rng.uniform(0.95, 1.1)
    focus_start = length * rng.uniform(0.3, 0.5)
    focus_end = focus_start + length * rng.uniform(0.15, 0.35)
    recess = min(0.008, length * 0.25)
    glass = front * rng.uniform(0.72, 0.85)
    points = [
        [0.0, -0.005], [mount, -0.005], [mount, min(0.004, length * 0.15)], [radius, min(0.004, length * 0.15)],
        [radius, focus_start], [focus, focus_start + 0.001], [focus, focus_end], [radius, focus_end + 0.001],
        [front, length - 0.002], [front, length], [front - 0.0025, length], [glass, length - recess], [0.0, length - recess],
    ]
    names = ["lens"] * 11 + ["glass"]
    return lathe(np.array(points), names, sections=40)


def build_camera(rng: np.random.Generator) -> list[Part]:
    """A camera standing on its base at y = 0 with the lens pointing towards +z; metres."""
    style = STYLES[int(rng.integers(len(STYLES)))]
    sizes = _STYLE_SIZES_M[style]
    width, height, depth, lens_radius, lens_length = (rng.uniform(*r) for r in sizes)
    lens_radius = min(lens_radius, 0.46 * height)
    half_w, half_d = width / 2.0, depth / 2.0
    parts = [box([-half_w, 0.0, -half_d], [half_w, height, half_d], "body")]

    lens_x = 0.0 if style == "dslr" else width * rng.uniform(0.03, 0.12)
    lens_y = max(height * rng.uniform(0.45, 0.55), lens_radius * 1.1 + 0.002)
    lens = _lens(rng, lens_radius, lens_length)
    place = Y_TO_Z.copy()
    place[:3, 3] = [lens_x, lens_y, half_d]
    parts.append(lens.transformed(place))

    grip_width = width * rng.uniform(0.17, 0.25)
    grip_depth = depth * (rng.uniform(0.35, 0.6) if style != "compact" else rng.uniform(0.15, 0.3))
    grip_height = height * rng.uniform(0.8, 0.95)
    grip_round = min(grip_width, grip_depth) * 0.5
    parts.append(box([-half_w, 0.0, half_d - 0.002], [-half_w + grip_width - grip_round, grip_height, half_d + grip_depth], "grip"))
    parts.append(box([-half_w, 0.0, half_d - 0.002], [-half_w + grip_width, grip_height, half_d + grip_depth - grip_round], "grip"))
    parts.append(cylinder_y([-half_w + grip_width - grip_round, grip_height / 2, half_d + grip_depth - grip_round], grip_round, grip_height, "grip", sections=20))

    if style == "dslr":  # pentaprism hump over the lens
        hump_w, hump_h = width * rng.uniform(0.3, 0.42), height * rng.uniform(0.16, 0.26)
        parts.append(box([lens_x - hump_w / 2, height - 0.002, -half_d], [lens_x + hump_w / 2, height + hump_h, half_d * 0.4], "viewfinder"))
        finder_x, finder_y = lens_x, height + hump_h * 0.4
    elif style == "mirrorless" and rng.random() < 0.7:  # electronic viewfinder hump
        hump_w, hump_h = width * rng.uniform(0.2, 0.3), height * rng.uniform(0.12, 0.2)
        parts.append(box([lens_x - hump_w / 2, height - 0.002, -half_d], [lens_x + hump_w / 2, height + hump_h, half_d * 0.2], "viewfinder"))
        finder_x, finder_y = lens_x, height + hump_h * 0.3
    else:  # a window in the body's corner
        finder_x, finder_y = half_w * rng.uniform(0.4, 0.7), height * 0.82
        parts.append(box([finder_x - 0.007, finder_y - 0.005, half_d - 0.002], [finder_x + 0.007, finder_y + 0.005, half_d + 0.001], "viewfinder"))
    eyepiece = rng.uniform(0.006, 0.014)
    parts.append(box([finder_x - 0.012, finder_y - 0.009, -half_d - eyepiece], [finder_x + 0.012, finder_y + 0.009, -half_d + 0.002], "viewfinder"))

    button_r = rng.uniform(0.004, 0.006)
    parts.append(cylinder_y([-half_w + grip_width * 0.5, grip_height + 0.0015, half_d + grip_depth * 0.3], button_r, 0.004, "button", sections=16))  # shutter, on the grip
    dial_r = rng.uniform(0.008, 0.013)
    dial_x = half_w - dial_r - width * rng.uniform(0.03, 0.1)
    parts.append(cylinder_y([dial_x, height + 0.003, 0.0], dial_r, 0.008, "button", sections=24))
    return parts
