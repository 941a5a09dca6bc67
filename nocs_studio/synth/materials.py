"""Per-instance surface materials: a finish per part (colour, pattern or photograph, gloss, sensor dropout).

Patterns are solid textures in the object's NOCS coordinates, so they stay on the object under
any pose. Photographs (``photos``) print on the plane a face looks along (a box's faces) or wrap
around the y axis (a can's or a canister's label). Colours are linear RGB.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..categories import BOTTLE, BOWL, CAMERA, CAN, LAPTOP, MUG
from .photos import COLOUR_PHOTOS, GREY_TEXTURES, photo_linear, sample_photo
from .shapes import ShapeInstance
from .textures import pattern_values, planar_coordinates

PHOTO_PATTERNS = ("photo", "photo_wrap")
"""Patterns that print ``Finish.photo``: on the faces' planes, or wrapped around the y axis."""


@dataclass(frozen=True)
class Finish:
    """How one part looks.

    Attributes:
        color: (3,) linear RGB base colour.
        specular: highlight strength (0 matte .. ~1 metal or glass).
        shininess: Blinn-Phong exponent (sharper highlights when larger).
        pattern: one of ``textures.PATTERNS`` (blends ``color`` towards ``pattern_color``) or of
            ``PHOTO_PATTERNS`` (the photograph times ``color``).
        pattern_color: (3,) linear RGB second colour.
        frequency: pattern cells (photographs: photo widths) per NOCS unit (per metre for scene surfaces).
        seed: the pattern's noise seed (a photograph's offset and mirroring; 0: the photo's top-left
            corner at the texture origin, not mirrored).
        depth_dropout: chance that a depth sensor returns nothing here (glass, screens).
        photo: a ``photos.PHOTOS`` name for the photo patterns.
        photo_size: the photograph's longer side in pixels (about the size it is seen at).
    """

    color: tuple[float, float, float]
    specular: float = 0.2
    shininess: float = 20.0
    pattern: str = "plain"
    pattern_color: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frequency: float = 8.0
    seed: int = 0
    depth_dropout: float = 0.0
    photo: str = ""
    photo_size: int = 128

    def albedo(self, points: np.ndarray, normals: np.ndarray | None = None) -> np.ndarray:
        """(N, 3) linear albedo at (N, 3) texture coordinates whose surfaces face (N, 3) ``normals``
        (in the same frame; they orient the flat prints, ``textures.planar_coordinates``)."""
        if self.pattern in PHOTO_PATTERNS:
            return self._photo_albedo(np.asarray(points, dtype=np.float64), normals)
        t = pattern_values(self.pattern, points, self.frequency, seed=self.seed, normals=normals)
        # blended as (3, N) columns (numpy broadcasts over (N, 3) rows in loops of 3, ~3x
        # slower), returned as the transposed view: the same values
        color, other = np.asarray(self.color, dtype=np.float64), np.asarray(self.pattern_color, dtype=np.float64)
        return (color[:, None] * (1.0 - t)[None, :] + other[:, None] * t[None, :]).T

    def _photo_albedo(self, points: np.ndarray, normals: np.ndarray | None) -> np.ndarray:
        if self.pattern == "photo_wrap":  # arc length around the NOCS y axis (x = z = 0.5), height
            dx, dz = points[:, 0] - 0.5, points[:, 2] - 0.5
            u, v = np.arctan2(dx, dz) * np.hypot(dx, dz), points[:, 1]
        else:
            u, v = planar_coordinates(points, normals)
        # seed 0: the photo's corner at the texture origin, unmirrored (a poster fitted to its frame)
        offset = np.random.default_rng(self.seed).random(3) if self.seed else np.array([0.0, 0.0, 1.0])
        if offset[2] < 0.5:
            u = -u
        image = photo_linear(self.photo, self.photo_size)
        colour = sample_photo(image, u * self.frequency + offset[0], -v * self.frequency + offset[1])
        return colour * np.asarray(self.color, dtype=np.float32)


@dataclass(frozen=True)
class Material:
    """The finishes of an instance's parts, indexed like ``ShapeInstance.part_names``."""

    finishes: tuple[Finish, ...]

    def evaluate(self, face_parts: np.ndarray, points: np.ndarray, normals: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Surface properties of samples on parts ``face_parts`` (N,) at texture coordinates (N, 3)
        with surface ``normals`` (N, 3) in the same frame (for flat prints; None: all face +y).

        Returns:
            ``(albedo (N, 3), specular (N,), shininess (N,), depth_dropout (N,))``.
        """
        n = len(face_parts)
        albedo = np.zeros((n, 3))
        specular, shininess, dropout = np.zeros(n), np.ones(n), np.zeros(n)
        for part in np.unique(face_parts):
            sel = np.flatnonzero(face_parts == part)
            finish = self.finishes[int(part)]
            # rows: take is ~4x faster
            albedo[sel] = finish.albedo(np.take(points, sel, axis=0), None if normals is None else np.take(normals, sel, axis=0))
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


def _photo_print(rng: np.random.Generator, specular: float, shininess: float, frequency: float, *, wrap: bool = False,
                 size: int = 128, colour_share: float = 0.75, depth_dropout: float = 0.0) -> Finish:
    """A photograph printed on a surface (a label, a box, a poster, a screen's picture): a colour
    photo, or a greyscale one tinted with a random colour."""
    if rng.random() < colour_share:
        photo = str(rng.choice(COLOUR_PHOTOS))
        v = float(rng.uniform(0.75, 1.0))
        tint = (v, v, v)
    else:
        photo = str(rng.choice(GREY_TEXTURES))
        tint = linear_from_hsv(rng.random(), rng.uniform(0.1, 0.7), rng.uniform(0.8, 1.0))
    return Finish(tint, specular, shininess, "photo_wrap" if wrap else "photo", (0.0, 0.0, 0.0), float(frequency),
                  int(rng.integers(1 << 30)), depth_dropout, photo, size)


def _printed_board(rng: np.random.Generator) -> Finish:
    """White with black dots, fiducial markers or checks (calibration boards, fiducial boxes), or a print."""
    white, black = _neutral(rng, 0.65, 0.95), _neutral(rng, 0.0, 0.04)
    kind = rng.choice(["dots", "dots", "markers", "markers", "checker", "photo"])
    if kind == "photo":
        return _photo_print(rng, float(rng.uniform(0.05, 0.4)), 30.0, float(rng.uniform(0.8, 2.0)))
    frequency = {"dots": rng.uniform(6, 24), "markers": rng.uniform(1.5, 6), "checker": rng.uniform(6, 18)}[str(kind)]
    return Finish(white, float(rng.uniform(0.05, 0.3)), 20.0, str(kind), black, float(frequency), int(rng.integers(1 << 30)))


def _dark_plastic(rng: np.random.Generator) -> Finish:
    return Finish(_neutral(rng, 0.005, 0.06), float(rng.uniform(0.2, 0.6)), float(rng.uniform(20, 80)))


_TOOL_HUES = (0.14, 0.5, 0.0, 0.07, 0.6, 0.33)
"""Power tool colours: yellow, teal, red, orange, blue, green."""


def _decorated(rng: np.random.Generator, base: tuple[float, float, float], specular: float, shininess: float, *, photo: float = 0.0, wrap: bool = False) -> Finish:
    """A printed or glazed surface: plain, bands, checks, noise or dots in a second colour, or (with
    chance ``photo``) a photograph, wrapped around the y axis when ``wrap``."""
    if photo and rng.random() < photo:
        return _photo_print(rng, specular, shininess, float(rng.uniform(0.5, 1.2)), wrap=wrap)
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
        return _decorated(rng, _vivid(rng), 0.5, 60.0, photo=0.3, wrap=True)
    if class_id == CAN:
        if part == "metal":
            return Finish(_neutral(rng, 0.55, 0.85), 1.2, 60.0)
        if rng.random() < 0.45:  # a paper label: soup, beans, tomatoes
            return _photo_print(rng, 0.4, 30.0, float(rng.uniform(0.4, 1.0)), wrap=True)
        return Finish(_vivid(rng), 0.8, 50.0, str(rng.choice(["stripes", "noise", "checker", "plain"])), _vivid(rng), float(rng.uniform(3, 12)), int(rng.integers(1 << 30)))
    if class_id in (BOWL, MUG):
        if theme.setdefault("wooden", class_id == BOWL and rng.random() < 0.2):
            return Finish(linear_from_hsv(0.08, 0.6, 0.55), 0.1, 10.0, "wood", linear_from_hsv(0.07, 0.7, 0.3), float(rng.uniform(15, 40)), int(rng.integers(1 << 30)))
        base = theme.setdefault("glaze", _vivid(rng) if rng.random() < 0.6 else _neutral(rng, 0.5, 0.95))
        if part == "handle" and rng.random() < 0.8:
            return Finish(base, 0.6, 70.0)
        return _decorated(rng, base, 0.6, 70.0, photo=0.12 if class_id == MUG else 0.05, wrap=True)
    if class_id == LAPTOP:
        shell = theme.setdefault("shell", _neutral(rng, 0.08, 0.8))
        if part == "keyboard":
            keys = _neutral(rng, 0.02, 0.12) if rng.random() < 0.7 else shell
            return Finish(keys, 0.1, 15.0, "grid", _neutral(rng, 0.0, 0.04), float(rng.uniform(45, 60)))
        if part == "screen":
            if rng.random() < 0.35:  # switched on, showing a picture
                return _photo_print(rng, 1.0, 150.0, float(rng.uniform(1.0, 1.4)), colour_share=1.0, depth_dropout=0.2)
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
    return _distractor_finish(part, rng, theme)


def _distractor_finish(part: str, rng: np.random.Generator, theme: dict) -> Finish:
    """The finish of a distractor's ``part`` (``shapes.distractors`` names them)."""
    if part == "pages":
        return Finish(linear_from_hsv(0.12, 0.12, 0.92), 0.05, 5.0, "stripes", linear_from_hsv(0.12, 0.2, 0.75), 120.0)
    if part == "screen":
        if rng.random() < 0.45:  # switched on, showing a picture
            return _photo_print(rng, 1.0, 150.0, float(rng.uniform(1.0, 1.4)), colour_share=1.0, depth_dropout=0.2)
        return Finish(_neutral(rng, 0.0, 0.04), 1.0, 150.0, depth_dropout=0.2)
    if part == "blob":
        return Finish(_neutral(rng, 0.2, 0.7), 0.1, 10.0, "noise", _neutral(rng, 0.1, 0.5), float(rng.uniform(5, 20)), int(rng.integers(1 << 30)))
    if part == "board" or (part == "box" and rng.random() < 0.25):
        return _printed_board(rng)
    if part in ("bezel", "stand", "foot"):  # a monitor's housing and stand share their plastic
        return theme.setdefault("housing", _dark_plastic(rng) if rng.random() < 0.85 else Finish(_neutral(rng, 0.35, 0.7), 0.8, 60.0))
    if part == "printed" or (part == "cover" and rng.random() < 0.3):
        return _photo_print(rng, float(rng.uniform(0.1, 0.5)), 30.0, float(rng.uniform(1.0, 2.5)))
    if part == "cardboard":
        kraft = linear_from_hsv(rng.uniform(0.07, 0.1), rng.uniform(0.35, 0.6), rng.uniform(0.45, 0.75))
        return Finish(kraft, 0.05, 5.0, "noise", tuple(c * 0.8 for c in kraft), float(rng.uniform(10, 40)), int(rng.integers(1 << 30)))
    if part == "tape":
        return Finish(linear_from_hsv(rng.uniform(0.07, 0.11), rng.uniform(0.2, 0.6), rng.uniform(0.6, 0.85)), 0.7, 60.0)
    if part == "housing":
        return Finish(linear_from_hsv(float(rng.choice(_TOOL_HUES)), rng.uniform(0.7, 0.95), rng.uniform(0.6, 0.95)), 0.5, 40.0)
    if part in ("grip", "battery", "tyre"):
        return Finish(_neutral(rng, 0.01, 0.08), 0.15, 15.0, "noise", _neutral(rng, 0.0, 0.03), 60.0, int(rng.integers(1 << 30)))
    if part in ("chuck", "gripper"):
        return Finish(_neutral(rng, 0.3, 0.6), 1.0, 80.0) if rng.random() < 0.7 else _dark_plastic(rng)
    if part in ("toy", "toy_body"):
        return Finish(linear_from_hsv(rng.random(), rng.uniform(0.6, 1.0), rng.uniform(0.6, 1.0)), float(rng.uniform(0.3, 0.7)), 40.0)
    if part == "leaves":
        return Finish(linear_from_hsv(rng.uniform(0.25, 0.4), 0.8, rng.uniform(0.4, 0.8)), 0.4, 40.0)
    if part == "canister":
        base = _vivid(rng) if rng.random() < 0.6 else _neutral(rng, 0.6, 0.95)
        return _decorated(rng, base, 0.4, 40.0, photo=0.45, wrap=True)
    if part in ("lid", "cap"):
        return Finish(theme.setdefault("ink", _vivid(rng) if rng.random() < 0.7 else _neutral(rng)), 0.5, 50.0)
    if part == "barrel":
        return Finish(_neutral(rng, 0.6, 0.95) if rng.random() < 0.7 else theme.setdefault("ink", _vivid(rng)), 0.4, 40.0)
    if part == "link":
        return Finish(_neutral(rng, 0.6, 0.92) if rng.random() < 0.55 else linear_from_hsv(float(rng.choice((0.07, 0.6, 0.0))), 0.8, 0.8), 0.4, 40.0)
    if part == "joint":
        return _dark_plastic(rng) if rng.random() < 0.6 else Finish(_neutral(rng, 0.4, 0.7), 0.9, 60.0)
    return _decorated(rng, _vivid(rng) if rng.random() < 0.6 else _neutral(rng), float(rng.uniform(0.05, 0.7)), float(rng.uniform(10, 80)))


def sample_material(shape: ShapeInstance, rng: np.random.Generator) -> Material:
    """A random, category-plausible material for every part of ``shape``."""
    theme: dict = {}
    return Material(tuple(_part_finish(shape.class_id, part, rng, theme) for part in shape.part_names))


def plain_material(shape: ShapeInstance, color: tuple[float, float, float] = (0.5, 0.5, 0.5), *, specular: float = 0.0) -> Material:
    """One matte (or ``specular``) colour on every part: for tests and masks-only rendering."""
    return Material(tuple(Finish(color, specular, 10.0) for _ in shape.part_names))
