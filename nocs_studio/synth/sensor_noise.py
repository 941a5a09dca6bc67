"""Sensor realism: structured-light depth noise and dropout, and camera blur, noise and gamma.

The depth model follows the measured axial noise of a Kinect-class sensor (Nguyen, Izadi and
Lovell, 3DIMPVT 2012): sigma(z) = 1.2 mm + 1.9 mm * (z - 0.4 m)^2 (z in metres), plus missing
depth at depth discontinuities and on surfaces the projector pattern does not return from
(glass, screens: the renderer's per-pixel ``depth_dropout``), quantised to whole millimetres
as the public PNGs store it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DepthNoise:
    """Parameters of ``noisy_depth``.

    Attributes:
        sigma_m: (a, b, z0): sigma(z) = a + b * (z - z0)^2 metres.
        edge_jump_m: a depth step larger than this (or 3% of the depth) is a discontinuity.
        edge_dropout: chance that a pixel next to a discontinuity loses its depth.
        random_dropout: chance that any pixel loses its depth.
        quantum_m: the depth step of the output (1 mm: uint16 millimetre PNGs).
    """

    sigma_m: tuple[float, float, float] = (0.0012, 0.0019, 0.4)
    edge_jump_m: float = 0.02
    edge_dropout: float = 0.5
    random_dropout: float = 0.002
    quantum_m: float = 0.001


def depth_sigma(depth_m: np.ndarray, noise: DepthNoise = DepthNoise()) -> np.ndarray:
    """Axial noise standard deviation (metres) at each depth."""
    a, b, z0 = noise.sigma_m
    return a + b * (np.asarray(depth_m, dtype=np.float64) - z0) ** 2


def depth_edges(depth_m: np.ndarray, jump_m: float) -> np.ndarray:
    """(H, W) bool pixels on either side of a depth step (or next to missing depth)."""
    d = np.asarray(depth_m)
    if d.dtype != np.float32:
        d = d.astype(np.float64)
    edges = np.zeros(d.shape, dtype=bool)
    # neighbours along rows, then along columns, as slices (views, not copies)
    for a, b, lo, hi in ((d[:-1], d[1:], edges[:-1], edges[1:]), (d[:, :-1], d[:, 1:], edges[:, :-1], edges[:, 1:])):
        # two missing depths (0, 0) never pass: |a - b| = 0 is not above the threshold
        step = np.abs(a - b) > np.maximum(d.dtype.type(jump_m), d.dtype.type(0.03) * np.maximum(a, b))
        lo |= step
        hi |= step
    return edges & (d > 0)


def noisy_depth(
    depth_m: np.ndarray,
    rng: np.random.Generator,
    *,
    dropout: np.ndarray | None = None,
    noise: DepthNoise = DepthNoise(),
) -> np.ndarray:
    """A sensor-like copy of a clean depth map (float32 metres, 0 = no depth).

    Args:
        depth_m: (H, W) clean depth, 0 where there is none.
        rng: the random stream (the result is a pure function of it and the inputs).
        dropout: optional (H, W) per-pixel chance of losing depth (from the materials).
        noise: the noise model.
    """
    # float32 throughout: its steps (~0.1 um at 1 m) are far finer than the 1 mm result
    clean = np.asarray(depth_m, dtype=np.float32)
    valid = clean > 0
    noisy = clean + standard_normal(rng, clean.shape) * depth_sigma(clean, noise).astype(np.float32)
    # random, edge and surface dropout are independent: one draw against the chance of any
    keep = np.where(depth_edges(clean, noise.edge_jump_m), np.float32(1.0 - noise.edge_dropout), np.float32(1.0))
    keep *= np.float32(1.0 - noise.random_dropout)
    if dropout is not None:
        keep *= np.float32(1.0) - np.asarray(dropout, dtype=np.float32)
    lose = rng.random(clean.shape, dtype=np.float32) >= keep
    noisy = np.rint(noisy / np.float32(noise.quantum_m)) * np.float32(noise.quantum_m)
    return np.where(valid & ~lose & (noisy > 0), noisy, np.float32(0.0))


_NORMAL_CODES = 1 << 16


def _normal_quantiles() -> np.ndarray:
    """(65536,) float32: the standard normal's quantiles at the centres of 65536 equal-probability
    cells, scaled to unit variance (the cells' truncation at 4.3 sigma takes 0.05 % of it)."""
    from scipy.special import ndtri

    quantiles = ndtri((np.arange(_NORMAL_CODES) + 0.5) / _NORMAL_CODES)
    return (quantiles / quantiles.std()).astype(np.float32)


_NORMAL_QUANTILES = _normal_quantiles()


def standard_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """float32 standard normal noise from 16-bit uniform codes through a quantile table.

    65536 equally likely values (steps under 0.004 sigma within 3 sigma, none beyond 4.3
    sigma), 4x faster than numpy's float32 ziggurat (2.3 vs 9.5 ms for a 640x480 colour
    image), which was a twentieth of a frame; the noise it drives is rounded to whole
    millimetres and 8-bit codes.
    """
    codes = rng.integers(0, _NORMAL_CODES, size=shape, dtype=np.uint16)
    return np.take(_NORMAL_QUANTILES, codes)


@dataclass(frozen=True)
class CameraNoise:
    """Ranges that ``noisy_color`` draws from, per image.

    Attributes:
        blur_sigma_px: Gaussian blur (defocus, motion) standard deviation range.
        noise_sigma: additive Gaussian noise range (fraction of full scale).
        gamma: exponent range applied to the [0, 1] image (under 1 brightens).
        gain: multiplicative exposure range.
    """

    blur_sigma_px: tuple[float, float] = (0.0, 0.9)
    noise_sigma: tuple[float, float] = (0.0, 0.015)
    gamma: tuple[float, float] = (0.85, 1.15)
    gain: tuple[float, float] = (0.85, 1.1)


_CURVE_STEPS = 65535
"""Entries - 1 of ``noisy_color``'s exposure table: a multiple of 255, so 8-bit values hit entries."""


def noisy_color(rgb: np.ndarray, rng: np.random.Generator, *, noise: CameraNoise = CameraNoise()) -> np.ndarray:
    """A camera-like copy of an 8-bit image: blur, exposure gain, gamma, then sensor noise."""
    import cv2

    sigma = rng.uniform(*noise.blur_sigma_px)
    blurred = sigma > 0.3
    if blurred:
        image = np.asarray(rgb, dtype=np.float32) / np.float32(255.0)
        image = cv2.GaussianBlur(image, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)
    gain = rng.uniform(*noise.gain)
    gamma = rng.uniform(*noise.gamma)
    # gain and gamma from a 16-bit table (4x faster than the power per pixel): exact for an
    # unblurred image (its values k / 255 fall on entries k * 257), within 1e-4 after a blur
    curve = (np.clip(np.arange(_CURVE_STEPS + 1) / _CURVE_STEPS * gain, 0.0, 1.0) ** gamma * 255.0).astype(np.float32)
    if blurred:
        np.clip(image, 0.0, 1.0, out=image)  # a table index in range whatever the blur's rounding
        image *= np.float32(_CURVE_STEPS)
        image += np.float32(0.5)
        exposed = np.take(curve, image.astype(np.uint16))
    else:  # the 8-bit codes' own entries
        exposed = np.take(curve[:: _CURVE_STEPS // 255], np.asarray(rgb, dtype=np.uint8))
    grain = standard_normal(rng, exposed.shape)
    grain *= np.float32(rng.uniform(*noise.noise_sigma) * 255.0)
    grain += exposed
    np.rint(grain, out=grain)
    np.clip(grain, 0.0, 255.0, out=grain)
    return grain.astype(np.uint8)
