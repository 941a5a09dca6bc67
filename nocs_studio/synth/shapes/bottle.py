"""Bottles: a lathe profile (body, shoulder, neck) with a separate screw cap on top (+y)."""

from __future__ import annotations

import numpy as np

from .parts import Part, lathe, rounded_profile_corner

HEIGHT_RANGE_M = (0.16, 0.32)
"""Total height including the cap (a small juice bottle to a wine bottle)."""


def build_bottle(rng: np.random.Generator) -> list[Part]:
    """A bottle standing on y = 0 with its cap at the top; sizes in metres."""
    height = rng.uniform(*HEIGHT_RANGE_M)
    radius = height * rng.uniform(0.12, 0.21)
    cap_height = rng.uniform(0.012, 0.028)
    neck_radius = max(0.009, radius * rng.uniform(0.26, 0.5))
    cap_radius = neck_radius * rng.uniform(1.06, 1.25)
    body_top = (height - cap_height) * rng.uniform(0.45, 0.72)
    shoulder_top = body_top + (height - cap_height - body_top) * rng.uniform(0.25, 0.7)
    neck_top = height - cap_height * rng.uniform(0.55, 0.8)  # the cap sleeves over the neck top
    waist = rng.uniform(0.88, 1.0) if rng.random() < 0.4 else 1.0
    punt = rng.uniform(0.0, 0.012) if rng.random() < 0.5 else 0.0

    bevel = radius * rng.uniform(0.06, 0.2)
    body = [[0.0, punt], [radius * 0.7, 0.0]]
    body += rounded_profile_corner([radius, 0.0], [radius * 0.7, 0.0], [radius, body_top], bevel).tolist()
    for t in np.linspace(0.15, 0.85, 5):  # an optional waist, widest at the ends
        body.append([radius * (1.0 - (1.0 - waist) * np.sin(np.pi * t)), t * body_top])
    body.append([radius, body_top])
    shoulder_power = rng.uniform(0.6, 2.0)  # round (wine) to sloped (water) shoulders
    for t in np.linspace(0.0, 1.0, 10)[1:]:
        blend = (1.0 - np.cos(np.pi * t)) / 2.0
        r = radius + (neck_radius - radius) * blend**shoulder_power
        body.append([r, body_top + t * (shoulder_top - body_top)])
    cap_bottom = height - cap_height
    if rng.random() < 0.5:  # a lip ring below the cap
        lip_y = shoulder_top + (cap_bottom - shoulder_top) * rng.uniform(0.4, 0.8)
        body += [[neck_radius, lip_y - 0.003], [neck_radius * 1.12, lip_y - 0.0015], [neck_radius * 1.12, lip_y], [neck_radius, lip_y + 0.0015]]
    body += [[neck_radius, neck_top], [0.0, neck_top]]

    cap_bevel = cap_radius * 0.15
    cap = [[0.0, cap_bottom], [cap_radius, cap_bottom]]
    cap += rounded_profile_corner([cap_radius, height], [cap_radius, cap_bottom], [0.0, height], cap_bevel).tolist()
    cap += [[0.0, height]]
    return [lathe(np.array(body), "body"), lathe(np.array(cap), "cap", sections=32)]
