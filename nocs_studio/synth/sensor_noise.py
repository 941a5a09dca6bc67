"""Sensor realism: structured-light / stereo depth noise and holes, and camera blur, noise and gamma.

The depth model follows the measured axial noise of a Kinect-class sensor (Nguyen, Izadi and
Lovell, 3DIMPVT 2012): sigma(z) = 1.2 mm + 1.9 mm * (z - 0.4 m)^2 (z in metres), quantised to
whole millimetres as the public PNGs store it, with the holes RealSense and Kinect frames show:

- at depth discontinuities (a pixel either side, at random);
- the occlusion band beside every foreground edge (``occlusion_shadow``): surface the second
  view of the sensor (the stereo partner or the projector, ``baseline_m`` to one side) cannot
  see, as wide as the disparity step, plus the image border it does not overlap;
- blobs on surfaces the pattern does not come back from (``surface_dropout``): black and very
  dark ones, glossy ones facing the sensor (glare), and glass or screens (the materials'
  ``depth_dropout``). Real holes are patches, not single pixels, so these are drawn against a
  smooth random field (``coherent_field``).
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
        baseline_m: range of the distance to the sensor's second view (stereo partner or
            projector: 5 cm on a RealSense D435, 7.5 cm on a Kinect v1).
        partner_right: chance that the second view is to the right (bands left of objects).
        border_band: chance that the band along the image's edge shows (raw or aligned depth:
            a colour camera with a narrower view than the depth camera crops it away).
        hole_size_px: the size of the patches surfaces lose (``coherent_field``).
    """

    sigma_m: tuple[float, float, float] = (0.0012, 0.0019, 0.4)
    edge_jump_m: float = 0.02
    edge_dropout: float = 0.5
    random_dropout: float = 0.002
    quantum_m: float = 0.001
    baseline_m: tuple[float, float] = (0.04, 0.08)
    partner_right: float = 0.7
    border_band: float = 0.5
    hole_size_px: float = 3.0


@dataclass(frozen=True)
class SurfaceHoles:
    """Which surfaces a depth sensor loses (``surface_dropout``).

    Attributes:
        dark_albedo: linear luminance below which returns fade (0.012: about sRGB 30 of 255).
        dark_dropout: chance of a hole on a black (albedo 0) surface.
        glare_cos: cosine of the angle between the normal and the line of sight above which a
            glossy surface dazzles the sensor.
        glare_dropout: chance of a hole on a fully glossy (specular >= 1) surface facing the sensor.
    """

    dark_albedo: float = 0.012
    dark_dropout: float = 0.6
    glare_cos: float = 0.985
    glare_dropout: float = 0.7


def surface_dropout(albedo: np.ndarray, specular: np.ndarray, normals: np.ndarray, points: np.ndarray,
                    holes: SurfaceHoles = SurfaceHoles()) -> np.ndarray:
    """(N,) chance that a depth sensor loses surface points: dark ones and glossy ones facing it.

    Args:
        albedo: (N, 3) linear albedo.
        specular: (N,) highlight strength (the materials' ``specular``).
        normals: (N, 3) unit normals (camera frame, facing the camera).
        points: (N, 3) the points in the camera frame (the sensor at the origin).
    """
    luminance = np.asarray(albedo) @ np.array([0.2126, 0.7152, 0.0722])
    dark = holes.dark_dropout * np.clip(1.0 - luminance / holes.dark_albedo, 0.0, 1.0)
    points = np.asarray(points, dtype=np.float64)
    facing = -np.einsum("ij,ij->i", normals, points) / np.maximum(np.linalg.norm(points, axis=1), 1e-12)
    glare = holes.glare_dropout * np.clip(specular, 0.0, 1.0) * np.clip((facing - holes.glare_cos) / (1.0 - holes.glare_cos), 0.0, 1.0)
    return 1.0 - (1.0 - dark) * (1.0 - glare)


def combine_chances(*chances: np.ndarray) -> np.ndarray:
    """The chance that at least one of independent events happens."""
    keep = 1.0
    for chance in chances:
        keep = keep * (1.0 - np.asarray(chance))
    return 1.0 - keep


def occlusion_shadow(depth_m: np.ndarray, fx: float, baseline_m: float, *, partner_right: bool = True, border: bool = True) -> np.ndarray:
    """(H, W) bool: pixels a two-view depth sensor cannot measure (stereo occlusion / projector shadow).

    The second view (the stereo partner, or the projector of a structured-light sensor) sits
    ``baseline_m`` to the right (``partner_right``) or left of the camera, rows being epipolar
    lines. It sees a point of column u at u - d(u), d = fx * baseline / z the disparity. The
    point is hidden from it when a pixel further towards it lands at or beyond that position
    (a foreground edge: its band is as wide as the disparity step), and is outside its view
    when u - d < -0.5 (with ``border``: the band along the image's edge on the side away from
    the partner). Pixels without depth neither occlude nor are reported.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    if not partner_right:
        return occlusion_shadow(depth[:, ::-1], fx, baseline_m, border=border)[:, ::-1]
    valid = depth > 0
    width = depth.shape[1]
    disparity = np.where(valid, fx * baseline_m / np.where(valid, depth, 1.0), 0.0)
    seen_at = np.where(valid, np.arange(width)[None, :] - disparity, np.inf)
    # the smallest partner column of the pixels to the right of each pixel
    beyond = np.minimum.accumulate(seen_at[:, ::-1], axis=1)[:, ::-1]
    right = np.full_like(beyond, np.inf)
    right[:, :-1] = beyond[:, 1:]
    # a tie (two pixel centres on one partner pixel): the nearer one is seen; the partner's
    # image spans columns -0.5 .. width - 0.5
    hidden = right <= seen_at
    if border:
        hidden |= seen_at < -0.5
    return valid & hidden


@dataclass(frozen=True)
class SensorGeometry:
    """Where a depth sensor's second view is (``occlusion_shadow``'s arguments)."""

    baseline_m: float
    partner_right: bool
    border: bool

    def shadow(self, depth_m: np.ndarray, fx: float) -> np.ndarray:
        """``occlusion_shadow`` of ``depth_m`` for this sensor."""
        return occlusion_shadow(depth_m, fx, self.baseline_m, partner_right=self.partner_right, border=self.border)


def sample_sensor(rng: np.random.Generator, noise: DepthNoise = DepthNoise()) -> SensorGeometry:
    """A random depth sensor's geometry (per frame, or once per sequence)."""
    baseline, right, border = rng.uniform(*noise.baseline_m), rng.random(), rng.random()
    return SensorGeometry(float(baseline), bool(right < noise.partner_right), bool(border < noise.border_band))


_BLUR_GAIN: dict[float, float] = {}
"""Per blur size, the standard deviation a Gaussian blur leaves of unit white noise."""


def coherent_field(rng: np.random.Generator, shape: tuple[int, int], size_px: float) -> np.ndarray:
    """(H, W) float32 standard normal noise, smooth over about ``size_px`` pixels (a Gaussian blur of
    white noise, rescaled to unit variance): a pixel below ``ndtri(p)`` is in a patch with chance p."""
    import cv2

    field = standard_normal(rng, shape)
    field = cv2.GaussianBlur(field, (0, 0), sigmaX=size_px, sigmaY=size_px, borderType=cv2.BORDER_REFLECT)
    if size_px not in _BLUR_GAIN:  # separable: the 1-D kernel's sum of squared weights
        kernel = cv2.getGaussianKernel(int(2 * round(4 * size_px) + 1), size_px)  # OpenCV's size for float32
        _BLUR_GAIN[size_px] = float(np.sum(kernel**2))
    field *= np.float32(1.0 / _BLUR_GAIN[size_px])
    return field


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
    holes: np.ndarray | None = None,
    shadow: np.ndarray | None = None,
    noise: DepthNoise = DepthNoise(),
) -> np.ndarray:
    """A sensor-like copy of a clean depth map (float32 metres, 0 = no depth).

    Args:
        depth_m: (H, W) clean depth, 0 where there is none.
        rng: the random stream (the result is a pure function of it and the inputs).
        dropout: optional (H, W) per-pixel chance of losing depth, pixel by pixel.
        holes: optional (H, W) per-pixel chance of losing depth in patches
            (``noise.hole_size_px``; the renderer's ``depth_dropout``: dark, glossy, glass).
        shadow: optional (H, W) bool pixels the sensor cannot see (``occlusion_shadow``).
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
    if holes is not None:
        chance = np.asarray(holes, dtype=np.float32)
        where = np.flatnonzero(chance > 0)
        if len(where):
            from scipy.special import ndtri

            field = coherent_field(rng, clean.shape, noise.hole_size_px).reshape(-1)
            lose.reshape(-1)[where] |= np.take(field, where) < ndtri(np.minimum(np.take(chance.reshape(-1), where), 1.0))
    if shadow is not None:
        lose |= np.asarray(shadow, dtype=bool)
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
