"""Per-instance surface materials: a finish per part (colour, pattern, gloss, sensor dropout).

Patterns are solid textures in the object's NOCS coordinates, so they stay on the object under
any pose. Colours are linear RGB.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..categories import BOTTLE, BOWL, CAMERA, CAN, LAPTOP, MUG
from .shapes import ShapeInstance
from .textures import pattern_values


@dataclass(frozen=True)
class Finish:
    """How one part looks.

    Attributes:
        color: (3,) linear RGB base colour.
        specular: highlight strength (0 matte .. ~1 metal or glass).
        shininess: Blinn-Phong exponent (sharper highlights when larger).
        pattern: one of ``textures.PATTERNS``; blends ``color`` towards ``pattern_color``.
        pattern_color: (3,) linear RGB second colour.
        frequency: pattern cells per NOCS unit (per metre for scene surfaces).
        seed: the pattern's noise seed.
        depth_dropout: chance that a depth sensor returns nothing here (glass, screens).
    """

    color: tuple[float, float, float]
    specular: float = 0.2
    shininess: float = 20.0
    pattern: str = "plain"
    pattern_color: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frequency: float = 8.0
    seed: int = 0
    depth_dropout: float = 0.0

    def albedo(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) linear albedo at (N, 3) texture coordinates."""
        t = pattern_values(self.pattern, points, self.frequency, seed=self.seed)
        # blended as (3, N) columns (numpy broadcasts over (N, 3) rows in loops of 3, ~3x
        # slower), returned as the transposed view: the same values
        color, other = np.asarray(self.color, dtype=np.float64), np.asarray(self.pattern_color, dtype=np.float64)
        return (color[:, None] * (1.0 - t)[None, :] + other[:, None] * t[None, :]).T


@dataclass(frozen=True)
class Material:
    """The finishes of an instance's parts, indexed like ``ShapeInstance.part_names``."""

    finishes: tuple[Finish, ...]

    def evaluate(self, face_parts: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Surface properties of samples on parts ``face_parts`` (N,) at texture coordinates (N, 3).

        Returns:
            ``(albedo (N, 3), specular (N,), shininess (N,), depth_dropout (N,))``.
        """
        n = len(face_parts)
        albedo = np.zeros((n, 3))
        specular, shininess, dropout = np.zeros(n), np.ones(n), np.zeros(n)
        for part in np.unique(face_parts):
            sel = np.flatnonzero(face_parts == part)
            finish = self.finishes[int(part)]
            albedo[sel] = finish.albedo(np.take(points, sel, axis=0))  # rows: take is ~4x faster
            specular[sel] = finish.specular
            shininess[sel] = finish.shininess
            dropout[sel] = finish.depth_dropout
        return albedo, specular, shininess, dropout


def linear_from_hsv(h: float, s: float, v: float) -> tuple[float, float, float]:
    """A linear RGB colour from display-space hue/saturation/value (all in [0, 1])."""
    i = int(h * 6.0) % 6
    f = h * 6.0 - int(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]
    return tuple(float(c) ** 2.2 for c in rgb)


def _vivid(rng: np.random.Generator) -> tuple[float, float, float]:
    return linear_from_hsv(rng.random(), rng.uniform(0.4, 0.95), rng.uniform(0.45, 0.95))


def _neutral(rng: np.random.Generator, low: float = 0.05, high: float = 0.9) -> tuple[float, float, float]:
    v = rng.uniform(low, high)
    tint = rng.uniform(-0.03, 0.03, size=3)
    return tuple(float(np.clip(v + t, 0, 1)) ** 2.2 for t in tint)


def _decorated(rng: np.random.Generator, base: tuple[float, float, float], specular: float, shininess: float) -> Finish:
    """A printed or glazed surface: plain, bands, checks, noise or dots in a second colour."""
    pattern = rng.choice(["plain", "plain", "stripes", "checker", "noise", "speckle"])
    frequency = {"stripes": rng.uniform(4, 18), "checker": rng.uniform(6, 20), "noise": rng.uniform(3, 10), "speckle": rng.uniform(15, 40)}.get(pattern, 8.0)
    return Finish(base, specular, shininess, str(pattern), _vivid(rng), float(frequency), int(rng.integers(1 << 30)))


def _part_finish(class_id: int, part: str, rng: np.random.Generator, theme: dict) -> Finish:
    """The finish of ``part`` of an instance of ``class_id``; ``theme`` shares colours between parts."""
    if class_id == BOTTLE:
        if part == "cap":
            return Finish(_vivid(rng) if rng.random() < 0.6 else _neutral(rng), 0.4, 40.0)
        if theme.setdefault("glass", rng.random() < 0.45):
            tint = [linear_from_hsv(0.3, 0.7, 0.35), linear_from_hsv(0.08, 0.8, 0.35), linear_from_hsv(0.55, 0.3, 0.6), _neutral(rng, 0.2, 0.5)][int(rng.integers(4))]
            return Finish(tint, 1.0, 120.0, "stripes", _vivid(rng), float(rng.uniform(1.5, 3.0)), depth_dropout=0.35)
        return _decorated(rng, _vivid(rng), 0.5, 60.0)
    if class_id == CAN:
        if part == "metal":
            return Finish(_neutral(rng, 0.55, 0.85), 1.2, 60.0)
        return Finish(_vivid(rng), 0.8, 50.0, str(rng.choice(["stripes", "noise", "checker", "plain"])), _vivid(rng), float(rng.uniform(3, 12)), int(rng.integers(1 << 30)))
    if class_id in (BOWL, MUG):
        if theme.setdefault("wooden", class_id == BOWL and rng.random() < 0.2):
            return Finish(linear_from_hsv(0.08, 0.6, 0.55), 0.1, 10.0, "wood", linear_from_hsv(0.07, 0.7, 0.3), float(rng.uniform(15, 40)), int(rng.integers(1 << 30)))
        base = theme.setdefault("glaze", _vivid(rng) if rng.random() < 0.6 else _neutral(rng, 0.5, 0.95))
        if part == "handle" and rng.random() < 0.8:
            return Finish(base, 0.6, 70.0)
        return _decorated(rng, base, 0.6, 70.0)
    if class_id == LAPTOP:
        shell = theme.setdefault("shell", _neutral(rng, 0.08, 0.8))
        if part == "keyboard":
            keys = _neutral(rng, 0.02, 0.12) if rng.random() < 0.7 else shell
            return Finish(keys, 0.1, 15.0, "grid", _neutral(rng, 0.0, 0.04), float(rng.uniform(45, 60)))
        if part == "screen":
            return Finish(_neutral(rng, 0.0, 0.05), 1.0, 150.0, "noise", linear_from_hsv(rng.random(), 0.5, 0.4), 4.0, int(rng.integers(1 << 30)), depth_dropout=0.2)
        if part == "touchpad":
            return Finish(tuple(c * 0.85 for c in shell), 0.3, 30.0)
        return Finish(shell, 0.5, 40.0)
    if class_id == CAMERA:
        if part == "glass":
            return Finish(linear_from_hsv(0.6, 0.5, 0.15), 1.5, 200.0, depth_dropout=0.3)
        if part in ("lens", "grip"):
            return Finish(_neutral(rng, 0.02, 0.1), 0.15 if part == "grip" else 0.4, 20.0, "noise" if part == "grip" else "stripes", _neutral(rng, 0.0, 0.05), 60.0 if part == "grip" else 25.0)
        if part == "button":
            return Finish(_neutral(rng, 0.5, 0.8), 0.9, 60.0)
        body = theme.setdefault("body", _neutral(rng, 0.02, 0.15) if rng.random() < 0.75 else _neutral(rng, 0.5, 0.8))
        return Finish(body, 0.3, 30.0, "noise", tuple(c * 0.7 for c in body), 80.0, int(rng.integers(1 << 30)))
    # distractors
    if part == "pages":
        return Finish(linear_from_hsv(0.12, 0.12, 0.92), 0.05, 5.0, "stripes", linear_from_hsv(0.12, 0.2, 0.75), 120.0)
    if part == "screen":
        return Finish(_neutral(rng, 0.0, 0.04), 1.0, 150.0, depth_dropout=0.2)
    if part == "blob":
        return Finish(_neutral(rng, 0.2, 0.7), 0.1, 10.0, "noise", _neutral(rng, 0.1, 0.5), float(rng.uniform(5, 20)), int(rng.integers(1 << 30)))
    return _decorated(rng, _vivid(rng) if rng.random() < 0.6 else _neutral(rng), float(rng.uniform(0.05, 0.7)), float(rng.uniform(10, 80)))


def sample_material(shape: ShapeInstance, rng: np.random.Generator) -> Material:
    """A random, category-plausible material for every part of ``shape``."""
    theme: dict = {}
    return Material(tuple(_part_finish(shape.class_id, part, rng, theme) for part in shape.part_names))


def plain_material(shape: ShapeInstance, color: tuple[float, float, float] = (0.5, 0.5, 0.5), *, specular: float = 0.0) -> Material:
    """One matte (or ``specular``) colour on every part: for tests and masks-only rendering."""
    return Material(tuple(Finish(color, specular, 10.0) for _ in shape.part_names))
