"""Lights and the shading model: Lambert + Blinn-Phong specular, hemispheric ambient, shadow rays.

Everything here works in linear RGB on flat arrays of surface samples in the camera frame;
``srgb_from_linear`` turns the result into display values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .raycasting import occluded

SHADOW_RAY_OFFSET_M = 5e-4
"""Shadow rays start this far off the surface along its normal, so a surface never shadows itself."""


@dataclass(frozen=True)
class Light:
    """A point light in the camera frame.

    Attributes:
        position: (3,) metres.
        color: (3,) linear RGB intensity (1 lights a white surface facing it fully).
    """

    position: np.ndarray
    color: np.ndarray


@dataclass(frozen=True)
class Lighting:
    """The lights of a scene plus the light that comes from everywhere.

    Attributes:
        lights: 1-4 point lights (shadowed).
        ambient: (3,) linear RGB light from above (unshadowed).
        up: (3,) unit vector, the scene's up in the camera frame; ambient light is weaker on
            surfaces facing down (half of it reaches a downward-facing surface).
    """

    lights: tuple[Light, ...]
    ambient: np.ndarray
    up: np.ndarray

    def transformed(self, rotation: np.ndarray, translation: np.ndarray) -> Lighting:
        """The same lighting in another frame (``p' = R p + t``)."""
        rotation = np.asarray(rotation, dtype=np.float64)
        return Lighting(
            tuple(Light(rotation @ l.position + translation, l.color) for l in self.lights),
            self.ambient,
            rotation @ self.up,
        )


def _srgb_formula(linear: np.ndarray) -> np.ndarray:
    """The sRGB encoding as 8-bit codes (float64 maths, rounded to the nearest code)."""
    x = np.clip(linear, 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


def _srgb_edges() -> np.ndarray:
    """(255,) float64: ``edges[k]`` is the smallest linear value that ``_srgb_formula`` codes above k.

    Found by bisection over the bit patterns of positive doubles (ordered like their values),
    so a table look-up against these edges gives exactly the formula's codes.
    """
    lo = np.zeros(255, dtype=np.float64).view(np.int64)  # bit patterns: formula(lo) <= k
    hi = np.ones(255, dtype=np.float64).view(np.int64)  # formula(hi) > k
    codes = np.arange(255)
    while np.any(hi - lo > 1):
        mid = lo + (hi - lo) // 2
        above = _srgb_formula(mid.view(np.float64)) > codes
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    return hi.view(np.float64)


_SRGB_EDGES = np.append(_srgb_edges(), np.inf)
_SRGB_CELLS = 4096
"""The look-up cells over [0, 1]: narrower than the closest two edges (1 / (255 * 12.92) apart,
at black), so a cell holds at most one edge and one comparison finishes the look-up."""
_SRGB_CELL_CODE = np.searchsorted(_SRGB_EDGES, np.arange(_SRGB_CELLS + 1) / _SRGB_CELLS, side="right").astype(np.uint8)
assert np.diff(_SRGB_EDGES[:-1]).min() > 1.0 / _SRGB_CELLS


def srgb_from_linear(linear: np.ndarray) -> np.ndarray:
    """Linear RGB in [0, 1] (clipped; NaN gives 0) to 8-bit sRGB.

    The same codes as the formula (``np.round(255 * srgb(x))``) from a cell table and one
    comparison with the code's upper edge: ~5x faster than the power function, which was a
    tenth of a frame's time.
    """
    x = np.fmin(np.fmax(linear, 0.0), 1.0)  # fmax/fmin map NaN to the bound, a valid cell
    code = _SRGB_CELL_CODE[(x * _SRGB_CELLS).astype(np.intp)]
    return code + (x >= _SRGB_EDGES[code])


def _linear_from_srgb_formula(srgb: np.ndarray) -> np.ndarray:
    x = np.asarray(srgb, dtype=np.float32) / 255.0
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


_SRGB_TO_LINEAR = _linear_from_srgb_formula(np.arange(256, dtype=np.uint8))


def linear_from_srgb(srgb: np.ndarray) -> np.ndarray:
    """8-bit sRGB to linear RGB in [0, 1] (float32); a 256-entry table, ~10x faster than the formula."""
    srgb = np.asarray(srgb)
    if srgb.dtype == np.uint8:
        return _SRGB_TO_LINEAR[srgb]
    return _linear_from_srgb_formula(srgb)


def _unit_columns(vectors: np.ndarray) -> np.ndarray:
    """(3, N) column vectors scaled to unit length (zero columns stay zero)."""
    length = np.sqrt(vectors[0] * vectors[0] + vectors[1] * vectors[1] + vectors[2] * vectors[2])
    return vectors / np.maximum(length, vectors.dtype.type(1e-12))


def _ambient_columns(n: np.ndarray, lighting: Lighting) -> np.ndarray:
    """(3, N) ambient irradiance of unit normals ``n`` (3, N), in their dtype: full from the up
    direction, half for surfaces facing down."""
    kind = n.dtype.type
    up = lighting.up.astype(n.dtype)
    facing_up = n[0] * up[0] + n[1] * up[1] + n[2] * up[2]
    return (kind(0.75) + kind(0.25) * facing_up)[None, :] * lighting.ambient.astype(n.dtype)[:, None]


def facing_lights(points: np.ndarray, normals: np.ndarray, lighting: Lighting) -> np.ndarray:
    """(L, N) bool: whether each surface point faces each light (a surface facing away is dark)."""
    if not lighting.lights:
        return np.zeros((0, len(points)), dtype=bool)
    # n . (light - p) = n . light - n . p: one pass over the points for all lights
    positions = np.array([light.position for light in lighting.lights], dtype=np.float64)
    return (normals @ positions.T).T > np.einsum("ij,ij->i", normals, points)[None, :]


_XYZ = np.dtype((np.void, 12))
"""Three float32s as one item (a ray's origin or direction)."""


def blocked_lights(scene, points: np.ndarray, normals: np.ndarray, lighting: Lighting, trace: np.ndarray | None = None) -> np.ndarray:
    """(L, N) bool: the lights that an occluder hides from each point (the shadows cast on it).

    One shadow ray per point and light it faces, all lights in one open3d call; points facing
    away from a light get no ray (False: they are not in a cast shadow, just turned away):
    that skips about a third of the rays, which cost more than the rest of the shading.

    Args:
        scene: an ``open3d.t.geometry.RaycastingScene`` holding the occluders.
        points: (N, 3) surface points.
        normals: (N, 3) their outward normals (rays start just above the surface).
        lighting: the lights.
        trace: (L, N) bool, the rays to cast; by default ``facing_lights(points, normals, lighting)``.
    """
    if trace is None:
        trace = facing_lights(points, normals, lighting)
    blocked = np.zeros(trace.shape, dtype=bool)
    if not trace.any():
        return blocked
    start = (points + SHADOW_RAY_OFFSET_M * normals).astype(np.float32)
    chosen = [np.flatnonzero(row) for row in trace]
    rays = np.empty((sum(len(c) for c in chosen), 6), dtype=np.float32)
    # origin and direction written as whole 12-byte items: ~2x faster than 3-float row slices
    halves = rays.view(_XYZ)
    at = 0
    for light, points_of in zip(lighting.lights, chosen):  # the rays of each light in one block
        origins = np.take(start, points_of, axis=0)  # rows: ~4x faster than fancy indexing
        # directions reach the light at t = 1: anything hit before it casts the shadow
        directions = light.position.astype(np.float32) - origins
        halves[at : at + len(points_of), 0] = origins.view(_XYZ)[:, 0]
        halves[at : at + len(points_of), 1] = directions.view(_XYZ)[:, 0]
        at += len(points_of)
    hidden = occluded(scene, rays, tfar=1.0)
    at = 0
    for row, points_of in zip(blocked, chosen):
        row[points_of] = hidden[at : at + len(points_of)]
        at += len(points_of)
    return blocked


def visibility(scene, points: np.ndarray, normals: np.ndarray, lighting: Lighting) -> np.ndarray:
    """(L, N) bool: whether each light reaches each point: the surface faces it and no occluder
    in the open3d ``scene`` blocks its shadow ray (see ``blocked_lights``)."""
    if len(points) == 0:
        return np.ones((len(lighting.lights), 0), dtype=bool)
    facing = facing_lights(points, normals, lighting)
    return facing & ~blocked_lights(scene, points, normals, lighting, facing)


def shade(
    points: np.ndarray,
    normals: np.ndarray,
    albedo: np.ndarray,
    specular: np.ndarray,
    shininess: np.ndarray,
    lighting: Lighting,
    lit: np.ndarray,
) -> np.ndarray:
    """(N, 3) linear RGB radiance of surface samples seen from the camera at the origin.

    Args:
        points: (N, 3) camera-frame points.
        normals: (N, 3) unit normals facing the camera.
        albedo: (N, 3) linear diffuse colour.
        specular: (N,) specular strength (0 matte, ~0.5 glossy plastic, ~1 metal / glass).
        shininess: (N,) Blinn-Phong exponent.
        lighting: the lights.
        lit: (L, N) bool light visibility from ``visibility`` (all True: no shadows).

    Returns:
        float32: the maths runs in float32 (half the memory traffic of float64; its error,
        ~1e-7, is far below the 8-bit output's 1/255 steps).
    """
    f32 = np.float32
    points = np.asarray(points, dtype=f32)
    normals = np.asarray(normals, dtype=f32)
    # the maths runs on (3, N) columns: numpy broadcasts a per-point factor over an (N, 3)
    # array in loops of 3 elements, ~2x slower overall; every value is the same IEEE float
    # operation as on rows (the dot products add x, y and z in that order, as einsum does)
    p, n = np.ascontiguousarray(points.T), np.ascontiguousarray(normals.T)
    view = _unit_columns(-p)
    diffuse = _ambient_columns(n, lighting)
    highlight = np.zeros_like(p)
    # normalised Blinn-Phong: a sharper highlight is brighter, its energy stays similar
    gain = (specular * (shininess + 8.0) / (8.0 * np.pi)).astype(f32)
    shininess = np.asarray(shininess, dtype=f32)
    glossy = gain > 0
    for light, reaches in zip(lighting.lights, lit):
        to_light = _unit_columns(light.position.astype(f32)[:, None] - p)
        cos_in = n[0] * to_light[0] + n[1] * to_light[1] + n[2] * to_light[2]
        on = reaches & (cos_in > 0)
        color = light.color.astype(f32)[:, None]
        diffuse += color * np.where(on, cos_in, f32(0.0))[None, :]
        sel = np.flatnonzero(on & glossy)  # the highlight only where it can be non-zero
        if len(sel):
            half = _unit_columns(np.take(to_light, sel, axis=1) + np.take(view, sel, axis=1))
            n_sel = np.take(n, sel, axis=1)
            cos_h = np.clip(n_sel[0] * half[0] + n_sel[1] * half[1] + n_sel[2] * half[2], f32(0.0), f32(1.0))
            # scattered into a full row and added everywhere (+0.0 elsewhere: no change)
            strength = np.zeros(len(cos_in), dtype=f32)
            strength[sel] = gain[sel] * np.power(cos_h, shininess[sel]) * cos_in[sel]
            highlight += color * strength[None, :]
    return np.ascontiguousarray((np.asarray(albedo, dtype=f32).T * diffuse + highlight).T)


def shadow_ratio(
    points: np.ndarray, normals: np.ndarray, lighting: Lighting, lit: np.ndarray
) -> np.ndarray:
    """(N, 3) how much of a diffuse surface's irradiance survives the shadows in ``lit``.

    Used to darken a background image (whose own lighting is unknown but assumed to be
    ``lighting``) where inserted objects block its lights.
    """
    # on (3, N) columns, like ``shade``
    p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).T)
    n = np.ascontiguousarray(np.asarray(normals, dtype=np.float64).T)
    full = _ambient_columns(n, lighting)
    shadowed = full.copy()
    for light, reaches in zip(lighting.lights, lit):
        to_light = _unit_columns(light.position[:, None] - p)
        cos_in = np.maximum(n[0] * to_light[0] + n[1] * to_light[1] + n[2] * to_light[2], 0.0)
        color = light.color[:, None]
        full += color * cos_in[None, :]
        shadowed += color * np.where(reaches, cos_in, 0.0)[None, :]
    return (shadowed / np.maximum(full, 1e-9)).T
