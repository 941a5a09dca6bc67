"""Real photographs for textures and backdrops: the sample images that ship in scikit-image's wheel.

Procedural patterns alone leave the detector to meet real print and real clutter for the first
time on real frames (it fired on cereal boxes, posters and monitors). These photographs are read
from the installed ``skimage/data`` folder, never downloaded (``skimage.data`` functions that
fetch with pooch are not used; the package is not even imported), and only those whose
docstring in ``skimage.data`` declares them public domain or CC0 are listed.

Photos are kept as linear-RGB float32 at a few sizes (a cereal box needs 128 pixels, a wall
512) and sampled with mirrored tiling, so a texture has no seams where it repeats.
"""

from __future__ import annotations

import hashlib
import importlib.util
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import NocsError


@dataclass(frozen=True)
class Photo:
    """One shipped sample image.

    Attributes:
        name: the ``skimage.data`` function that loads it.
        file: its file in ``skimage/data``.
        colour: a colour photograph (False: greyscale, tinted when used).
        licence: as the ``skimage.data`` docstring states it.
    """

    name: str
    file: str
    colour: bool
    licence: str


PHOTOS: tuple[Photo, ...] = (
    Photo("astronaut", "astronaut.png", True, "public domain (NASA)"),
    Photo("chelsea", "chelsea.png", True, "CC0 (Stefan van der Walt)"),
    Photo("coffee", "coffee.png", True, "CC0 (Rachel Michetti)"),
    Photo("rocket", "rocket.jpg", True, "public domain (SpaceX)"),
    Photo("brick", "brick.png", False, "CC0 (CC0Textures Bricks25)"),
    Photo("grass", "grass.png", False, "CC0 (linolafett, DeviantArt)"),
    Photo("gravel", "gravel.png", False, "CC0 (CC0Textures Gravel04)"),
    Photo("camera", "camera.png", False, "CC0 (Lav Varshney)"),
    Photo("text", "text.png", False, "public domain (Wikipedia)"),
    Photo("clock", "clock_motion.png", False, "public domain (Stefan van der Walt)"),
)
"""The photographs used, all in the scikit-image wheel (checked: ``photo_folder``)."""

COLOUR_PHOTOS = tuple(p.name for p in PHOTOS if p.colour)
GREY_TEXTURES = tuple(p.name for p in PHOTOS if not p.colour)
_BY_NAME = {p.name: p for p in PHOTOS}


def photo_folder() -> Path:
    """``skimage/data`` of the installed scikit-image (found without importing it).

    Raises:
        NocsError: scikit-image is not installed or its wheel lacks one of ``PHOTOS``.
    """
    spec = importlib.util.find_spec("skimage")
    if spec is None or not spec.submodule_search_locations:
        raise NocsError("the data engine's photo textures need scikit-image: .venv/bin/pip install scikit-image")
    folder = Path(next(iter(spec.submodule_search_locations))) / "data"
    missing = [p.file for p in PHOTOS if not (folder / p.file).is_file()]
    if missing:
        raise NocsError(f"{folder}: scikit-image's sample images {', '.join(missing)} are missing; reinstall scikit-image")
    return folder


@lru_cache(maxsize=1)
def photos_digest() -> str:
    """sha256 of the photographs' bytes (recorded with a dataset: other photos make other frames)."""
    folder = photo_folder()
    digest = hashlib.sha256()
    for photo in PHOTOS:
        digest.update(photo.name.encode())
        digest.update((folder / photo.file).read_bytes())
    return digest.hexdigest()


@lru_cache(maxsize=64)
def photo_linear(name: str, size: int) -> np.ndarray:
    """(H, W, 3) float32 linear RGB of photo ``name``, resized so that its longer side is ``size``.

    Read-only (shared by every finish that uses it). Greyscale photos come as three equal channels.
    """
    import cv2

    if name not in _BY_NAME:
        raise ValueError(f"unknown photo {name!r} (choose from {', '.join(_BY_NAME)})")
    path = photo_folder() / _BY_NAME[name].file
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise NocsError(f"{path}: cannot read scikit-image's sample image; reinstall scikit-image")
    image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    h, w = image.shape[:2]
    factor = size / max(h, w)
    if factor != 1.0:
        interpolation = cv2.INTER_AREA if factor < 1.0 else cv2.INTER_LINEAR
        image = cv2.resize(image, (max(1, round(w * factor)), max(1, round(h * factor))), interpolation=interpolation)
    linear = (image.astype(np.float32) / np.float32(255.0)) ** np.float32(2.2)
    linear.setflags(write=False)
    return linear


def mirrored(coordinate: np.ndarray, length: int) -> np.ndarray:
    """Integer pixel indices in [0, length) of real pixel coordinates, the image mirrored at its edges
    (a tile, its mirror image, the tile...: repeats without seams)."""
    period = 2 * length
    k = np.mod(np.floor(coordinate).astype(np.int64), period)
    return np.where(k < length, k, period - 1 - k)


def sample_photo(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, 3) colours of ``image`` at (N,) coordinates in image widths (u across, v down), mirrored
    tiling, nearest pixel (the photos are pre-shrunk to the size they are seen at)."""
    h, w = image.shape[:2]
    cols = mirrored(np.asarray(u, dtype=np.float64) * w, w)
    rows = mirrored(np.asarray(v, dtype=np.float64) * w, h)
    return np.take(image.reshape(-1, 3), rows * w + cols, axis=0)
