"""Per-frame files of the public NOCS data: colour, depth, composed depth, mask, coord (NOCS) and meta.

Each reader returns the array in the project's units (RGB uint8, depth float32 metres, NOCS float32
in [0, 1]) and raises ``DataError`` naming the file for a missing, corrupt, wrong-dtype or
wrong-shape file. Each writer is atomic and produces what the public code reads. Encodings (see
``shared/NOCS_FORMAT.md``):

- colour: 8-bit PNG in OpenCV's BGR channel order;
- depth: uint16 millimetres, 0 = no depth (legacy 3-channel files: depth = ch1 * 256 + ch2 of an
  OpenCV BGR read, i.e. G * 256 + R);
- composed depth (CAMERA, real background + objects): uint16 mm, 32001 = no depth;
- mask: 8-bit instance ids, 255 = background (3-channel files: the third channel of an OpenCV read);
- coord: 8-bit, R = 255 x, G = 255 y, B = 255 (1 - z), 0 outside the objects; values are rounded to
  the nearest step of 1/255 (halves up).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import DataError
from .atomic import atomic_write_bytes
from .meta import MetaLine, read_meta, write_meta
from .text import read_bytes

__all__ = [
    "COMPOSED_NO_DEPTH_MM",
    "MetaLine",
    "read_color",
    "read_composed_depth",
    "read_coord",
    "read_depth",
    "read_mask",
    "read_meta",
    "write_color",
    "write_composed_depth",
    "write_coord",
    "write_depth",
    "write_mask",
    "write_meta",
]

COMPOSED_NO_DEPTH_MM = 32001
"""The value of a ``_composed.png`` pixel without depth."""

MASK_BACKGROUND = 255
"""The instance id of background pixels in ``_mask.png``."""

_MAX_DEPTH_MM = np.iinfo(np.uint16).max


# ----------------------------------------------------------------------------------------- decoding
def _read_image(path: str | os.PathLike) -> tuple[Path, np.ndarray]:
    """Decode an image file unchanged (bit depth and channels kept); DataError if unusable."""
    path = Path(path)
    import cv2  # on first use: see ``synth.generate.worker_start_method``

    data = read_bytes(path, kind="an image file")
    image = None
    if data:
        # OpenCV logs decoder complaints to stderr; the DataError below says it in one line.
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
        try:
            image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
        except cv2.error:
            image = None
        finally:
            cv2.utils.logging.setLogLevel(level)
    if image is None:
        raise DataError(path, "not a readable image (corrupt, truncated or empty file)")
    return path, image


def _describe(image: np.ndarray) -> str:
    channels = 1 if image.ndim == 2 else image.shape[2]
    return f"{image.dtype} with {channels} channel{'s' if channels != 1 else ''}"


def _encode_png(image: np.ndarray) -> bytes:
    import cv2

    ok, buffer = cv2.imencode(".png", image)
    if not ok:
        raise ValueError(f"OpenCV could not encode a {image.dtype} image of shape {image.shape} as PNG")
    return buffer.tobytes()


def _check_2d(array: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(array)
    if array.ndim != 2 or array.size == 0:
        raise ValueError(f"{name} must be a non-empty (H, W) array, got shape {array.shape}")
    return array


# -------------------------------------------------------------------------------------------- colour
def read_color(path: str | os.PathLike) -> np.ndarray:
    """Read a colour image as (H, W, 3) uint8 RGB (grey is replicated, alpha dropped)."""
    path, image = _read_image(path)
    if image.dtype != np.uint8:
        raise DataError(path, f"colour image must be 8-bit, got {_describe(image)}")
    if image.ndim == 2:
        return np.repeat(image[:, :, None], 3, axis=2)
    if image.shape[2] == 3:
        return np.ascontiguousarray(image[:, :, ::-1])
    if image.shape[2] == 4:
        return np.ascontiguousarray(image[:, :, 2::-1])
    raise DataError(path, f"colour image must have 1, 3 or 4 channels, got {_describe(image)}")


def write_color(path: str | os.PathLike, rgb: np.ndarray) -> None:
    """Write (H, W, 3) uint8 RGB as a PNG (stored BGR, as OpenCV and the public data do)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8 or rgb.size == 0:
        raise ValueError(f"rgb must be a non-empty (H, W, 3) uint8 array, got {rgb.dtype} {rgb.shape}")
    atomic_write_bytes(path, _encode_png(np.ascontiguousarray(rgb[:, :, ::-1])))


# --------------------------------------------------------------------------------------------- depth
def _decode_depth_mm(path: Path, image: np.ndarray) -> np.ndarray:
    """uint16-range millimetres as int64, from a uint16 PNG or a legacy 8-bit 3-channel one."""
    if image.ndim == 2 and image.dtype == np.uint16:
        return image.astype(np.int64)
    if image.ndim == 3 and image.shape[2] >= 3 and image.dtype == np.uint8:
        # Legacy encoding G * 256 + R (BGR channels 1 and 2); widen first or uint8 wraps.
        return image[:, :, 1].astype(np.int64) * 256 + image[:, :, 2].astype(np.int64)
    raise DataError(
        path, f"depth must be a uint16 single-channel PNG (or legacy 8-bit 3-channel), got {_describe(image)}"
    )


def read_depth(path: str | os.PathLike) -> np.ndarray:
    """Read a depth PNG (uint16 mm, 0 = none) as (H, W) float32 metres."""
    path, image = _read_image(path)
    return (_decode_depth_mm(path, image) / 1000.0).astype(np.float32)


def _depth_to_mm(depth_m: np.ndarray, *, no_depth: int, limit_mm: int) -> np.ndarray:
    depth = np.asarray(_check_2d(depth_m, "depth_m"))
    if not np.issubdtype(depth.dtype, np.floating):
        depth = depth.astype(np.float64)
    valid = (depth > 0) & (depth < np.inf)  # finite and positive (NaN compares False)
    # whole-image operations, in place, instead of masked gathers and scatters: ~2.5x faster, the
    # same codes (float32 metres widen exactly; millimetres rounded half up in float64)
    mm = np.where(valid, depth, depth.dtype.type(0)).astype(np.float64)
    mm *= 1000.0
    mm += 0.5
    np.floor(mm, out=mm)
    if mm.max() >= limit_mm:
        raise ValueError(f"depth beyond {(limit_mm - 1) / 1000:g} m cannot be stored in this format")
    np.maximum(mm, 1.0, out=mm)  # a positive depth under 0.5 mm would round to "no depth": 1 mm
    codes = mm.astype(np.uint16)
    codes[~valid] = no_depth
    return codes


def write_depth(path: str | os.PathLike, depth_m: np.ndarray) -> None:
    """Write (H, W) metres as a uint16 millimetre PNG, rounded to 1 mm; 0 / non-finite = no depth.

    Raises:
        ValueError: depth of 65.535 m or more (not representable).
    """
    atomic_write_bytes(path, _encode_png(_depth_to_mm(depth_m, no_depth=0, limit_mm=_MAX_DEPTH_MM + 1)))


def read_composed_depth(path: str | os.PathLike) -> np.ndarray:
    """Read a CAMERA ``_composed.png`` as (H, W) float32 metres (32001 = no depth becomes 0)."""
    path, image = _read_image(path)
    mm = _decode_depth_mm(path, image)
    mm[mm == COMPOSED_NO_DEPTH_MM] = 0
    return (mm / 1000.0).astype(np.float32)


def write_composed_depth(path: str | os.PathLike, depth_m: np.ndarray) -> None:
    """Write a CAMERA composed depth (uint16 mm; 0 / non-finite stored as 32001 = no depth).

    Raises:
        ValueError: depth of 32.001 m or more (it would collide with the no-depth code).
    """
    mm = _depth_to_mm(depth_m, no_depth=COMPOSED_NO_DEPTH_MM, limit_mm=COMPOSED_NO_DEPTH_MM)
    atomic_write_bytes(path, _encode_png(mm))


# ---------------------------------------------------------------------------------------------- mask
def read_mask(path: str | os.PathLike) -> np.ndarray:
    """Read an instance mask as (H, W) uint8 ids (255 = background; 3-channel: the third channel)."""
    path, image = _read_image(path)
    if image.dtype != np.uint8:
        raise DataError(path, f"mask must be 8-bit, got {_describe(image)}")
    if image.ndim == 2:
        return image
    if image.shape[2] >= 3:
        return np.ascontiguousarray(image[:, :, 2])
    raise DataError(path, f"mask must have 1, 3 or 4 channels, got {_describe(image)}")


def write_mask(path: str | os.PathLike, ids: np.ndarray) -> None:
    """Write (H, W) instance ids (0..255, 255 = background) as a single-channel 8-bit PNG."""
    ids = _check_2d(ids, "ids")
    if not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"ids must be integers, got {ids.dtype}")
    if ids.min() < 0 or ids.max() > 255:
        raise ValueError(f"instance ids must lie in 0..255, got {ids.min()}..{ids.max()}")
    atomic_write_bytes(path, _encode_png(ids.astype(np.uint8)))


# --------------------------------------------------------------------------------------------- coord
def read_coord(path: str | os.PathLike) -> np.ndarray:
    """Read a NOCS map as (H, W, 3) float32 in [0, 1]: x = R/255, y = G/255, z = 1 - B/255.

    Background pixels (stored 0) read as (0, 0, 1); mask them with the instance mask. 16-bit
    coord PNGs (from other tools) are read with a step of 1/65535.
    """
    path, image = _read_image(path)
    if image.dtype not in (np.uint8, np.uint16):
        raise DataError(path, f"coord map must be 8- or 16-bit, got {_describe(image)}")
    if image.ndim != 3 or image.shape[2] < 3:
        raise DataError(path, f"coord map must have 3 channels, got {_describe(image)}")
    full = float(np.iinfo(image.dtype).max)
    nocs = image[:, :, 2::-1].astype(np.float32) / np.float32(full)  # BGR read -> R, G, B
    nocs[:, :, 2] = 1.0 - nocs[:, :, 2]
    return nocs


_BGR = np.dtype((np.void, 3))
"""A pixel's three bytes as one item."""


def write_coord(path: str | os.PathLike, nocs: np.ndarray, mask: np.ndarray) -> None:
    """Write a NOCS map as an 8-bit coord PNG; pixels outside ``mask`` are stored as 0.

    Args:
        path: the ``_coord.png`` to write.
        nocs: (H, W, 3) NOCS coordinates in [0, 1] (clipped), finite inside ``mask``.
        mask: (H, W) bool, the pixels of any object.
    """
    nocs = np.asarray(nocs)
    mask = np.asarray(mask, dtype=bool)
    if nocs.ndim != 3 or nocs.shape[2] != 3 or nocs.shape[:2] != mask.shape or nocs.size == 0:
        raise ValueError(f"nocs must be (H, W, 3) with mask (H, W), got {nocs.shape} and {mask.shape}")
    # only the object pixels, as flat rows gathered with np.take and scattered as 3-byte
    # items: ~3x faster than boolean-mask rows (numpy loops per element of a row)
    pixels = np.flatnonzero(mask)
    inside = np.take(nocs.reshape(-1, 3), pixels, axis=0).astype(np.float64)
    if not np.all(np.isfinite(inside)):
        raise ValueError("nocs has non-finite values inside the mask")
    bgr = np.clip(inside[:, ::-1], 0.0, 1.0)
    bgr[:, 0] = 1.0 - bgr[:, 0]
    codes = np.ascontiguousarray(np.floor(bgr * 255.0 + 0.5).astype(np.uint8))
    image = np.zeros(nocs.shape, dtype=np.uint8)
    image.reshape(-1).view(_BGR)[pixels] = codes.reshape(-1).view(_BGR)
    atomic_write_bytes(path, _encode_png(image))
