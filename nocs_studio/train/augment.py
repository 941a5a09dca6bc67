"""Training augmentation: the paper's colour gamma and gain and small in-plane rotation, and
the photometric changes real cameras add (``photometric_augment``).

The rotation moves image, instance masks, NOCS map and depth together: colour is interpolated
bilinearly, everything that is a label (instance ids, NOCS coordinates, depth) with the nearest
neighbour, so that no NOCS value or depth is ever a blend of two objects or of object and
background. Pixels rotated in from outside the image are black, unlabelled and without depth.

The photometric augmentation changes the colour image only: a RealSense or Kinect frame has
another white balance and exposure than rendered data, motion and defocus blur, sensor noise
and JPEG artefacts, and a model trained on clean renderings meets them for the first time on
real frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


def adjust_colour(rgb: np.ndarray, gamma: float, gain: float) -> np.ndarray:
    """``gain * (rgb / 255) ** gamma`` back to uint8 (the paper's gamma and gain augmentation)."""
    scaled = gain * np.power(rgb.astype(np.float32) / 255.0, gamma)
    return np.clip(np.rint(scaled * 255.0), 0, 255).astype(np.uint8)


def rotate_sample(
    rgb: np.ndarray,
    masks: np.ndarray,
    nocs: np.ndarray | None,
    depth_m: np.ndarray | None,
    angle_deg: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Rotate image, (G, H, W) bool masks, (H, W, 3) NOCS map and depth by ``angle_deg`` about the centre.

    Positive angles turn the image counter-clockwise (OpenCV's convention).
    """
    h, w = rgb.shape[:2]
    matrix = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), float(angle_deg), 1.0)

    def warp(array: np.ndarray, interpolation: int) -> np.ndarray:
        return cv2.warpAffine(array, matrix, (w, h), flags=interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    labels = np.zeros((h, w), np.uint16)
    for k, mask in enumerate(masks):
        labels[mask] = k + 1
    labels = warp(labels, cv2.INTER_NEAREST)
    rotated_masks = labels[None] == np.arange(1, len(masks) + 1, dtype=np.uint16)[:, None, None]
    rotated_nocs = warp(np.ascontiguousarray(nocs, dtype=np.float32), cv2.INTER_NEAREST) if nocs is not None else None
    rotated_depth = warp(np.ascontiguousarray(depth_m, dtype=np.float32), cv2.INTER_NEAREST) if depth_m is not None else None
    return warp(rgb, cv2.INTER_LINEAR), rotated_masks, rotated_nocs, rotated_depth


def augment_sample(
    rgb: np.ndarray,
    masks: np.ndarray,
    nocs: np.ndarray | None,
    depth_m: np.ndarray | None,
    rng: np.random.Generator,
    *,
    gamma_range: tuple[float, float] = (0.8, 1.0),
    gain_range: tuple[float, float] = (0.8, 1.0),
    rotation_deg: float = 5.0,
):
    """Random gamma and gain (uniform in their ranges) and rotation (uniform in +-``rotation_deg``)."""
    gamma = rng.uniform(*gamma_range)
    gain = rng.uniform(*gain_range)
    angle = rng.uniform(-rotation_deg, rotation_deg) if rotation_deg > 0 else 0.0
    rgb = adjust_colour(rgb, gamma, gain)
    if angle != 0.0:
        rgb, masks, nocs, depth_m = rotate_sample(rgb, masks, nocs, depth_m, angle)
    return rgb, masks, nocs, depth_m


@dataclass(frozen=True)
class Photometric:
    """Chances and ranges of ``photometric_augment`` (each change is drawn independently).

    Attributes:
        white_balance: (chance, spread): per-channel gains in [1 - spread, 1 + spread], their
            mean kept at 1 (a warm or cold cast).
        exposure: (chance, stops): brightness times 2 ** uniform(-stops, stops).
        blur: (chance, (low, high)): Gaussian blur (defocus) of that standard deviation in pixels.
        motion: (chance, (low, high)): a line blur of that length in pixels at a random angle.
        noise: (chance, (low, high)): Gaussian sensor noise of that standard deviation (fraction
            of full scale), stronger in the dark channels' shot noise.
        jpeg: (chance, (low, high)): JPEG re-encoding at a quality in that range.
    """

    white_balance: tuple[float, float] = (0.8, 0.15)
    exposure: tuple[float, float] = (0.8, 0.7)
    blur: tuple[float, tuple[float, float]] = (0.25, (0.5, 1.6))
    motion: tuple[float, tuple[int, int]] = (0.15, (3, 9))
    noise: tuple[float, tuple[float, float]] = (0.5, (0.004, 0.025))
    jpeg: tuple[float, tuple[int, int]] = (0.4, (30, 90))


def motion_kernel(length: int, angle_rad: float) -> np.ndarray:
    """A normalised (length x length) kernel: a line through the centre at ``angle_rad`` that spans
    ``length`` pixels along its steeper image axis (``length`` pixels, 8-connected)."""
    kernel = np.zeros((length, length), np.float32)
    c = (length - 1) / 2.0
    direction = np.array([np.cos(angle_rad), np.sin(angle_rad)])
    d = direction * c / np.abs(direction).max()
    cv2.line(kernel, (int(round(c - d[0])), int(round(c - d[1]))), (int(round(c + d[0])), int(round(c + d[1]))), 1.0, 1)
    return kernel / kernel.sum()


def jpeg_roundtrip(rgb: np.ndarray, quality: int) -> np.ndarray:
    """``rgb`` encoded as a JPEG of ``quality`` (OpenCV's encoder) and decoded again."""
    ok, data = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV encodes every uint8 image
        return rgb
    return cv2.imdecode(data, cv2.IMREAD_COLOR)[..., ::-1].copy()


def photometric_augment(rgb: np.ndarray, rng: np.random.Generator, *, settings: Photometric = Photometric()) -> np.ndarray:
    """A camera-like copy of an (H, W, 3) uint8 image: white balance, exposure, blur, noise, JPEG.

    In the order a camera applies them: the light and the gains first, then the optics and
    motion, the sensor's noise, and the compression last. Every draw comes from ``rng`` (the
    result is a pure function of it and the image), each change with its chance; geometry is
    untouched, so masks, NOCS maps and depth stay valid.
    """
    # the draws first, all of them whatever happens, so that one setting's chance does not shift the others'
    wb_on, ex_on, blur_on, motion_on, noise_on, jpeg_on = rng.random(6) < [
        settings.white_balance[0], settings.exposure[0], settings.blur[0], settings.motion[0], settings.noise[0], settings.jpeg[0]]
    gains = 1.0 + rng.uniform(-settings.white_balance[1], settings.white_balance[1], size=3)
    gains /= gains.mean()
    stops = rng.uniform(-settings.exposure[1], settings.exposure[1])
    sigma = rng.uniform(*settings.blur[1])
    length = int(rng.integers(settings.motion[1][0], settings.motion[1][1] + 1))
    angle = rng.uniform(0.0, np.pi)
    noise_sigma = rng.uniform(*settings.noise[1])
    quality = int(rng.integers(settings.jpeg[1][0], settings.jpeg[1][1] + 1))
    image = np.asarray(rgb, dtype=np.float32)
    scale = np.ones(3, np.float32)
    if wb_on:
        scale *= gains.astype(np.float32)
    if ex_on:
        scale *= np.float32(2.0**stops)
    if wb_on or ex_on:
        image = np.minimum(image * scale, np.float32(255.0))
    if blur_on:
        image = cv2.GaussianBlur(image, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)
    if motion_on:
        image = cv2.filter2D(image, -1, motion_kernel(length, angle), borderType=cv2.BORDER_REFLECT)
    if noise_on:  # read noise plus shot noise growing with the signal
        sigma_px = noise_sigma * 255.0 * np.sqrt(0.5 + 0.5 * image / np.float32(255.0))
        image = image + rng.standard_normal(image.shape, dtype=np.float32) * sigma_px
    out = np.clip(np.rint(image), 0, 255).astype(np.uint8)
    return jpeg_roundtrip(out, quality) if jpeg_on else out
