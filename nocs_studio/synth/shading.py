"""Lights and the shading model: Lambert + Blinn-Phong specular, hemispheric ambient, shadow rays.

Everything here works in linear RGB on flat arrays of surface samples in the camera frame;
``srgb_from_linear`` turns the result into display values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


def srgb_from_linear(linear: np.ndarray) -> np.ndarray:
    """Linear RGB in [0, 1] (clipped) to 8-bit sRGB."""
    x = np.clip(linear, 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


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


def ambient_term(normals: np.ndarray, lighting: Lighting) -> np.ndarray:
    """(N, 3) ambient irradiance: full from the up direction, half for surfaces facing down."""
    facing_up = normals @ lighting.up
    return (0.75 + 0.25 * facing_up)[:, None] * lighting.ambient[None, :]


def _unit_rows(vectors: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length (zero rows stay zero); einsum-based, ~3x faster than ``np.linalg.norm``."""
    length = np.sqrt(np.einsum("ij,ij->i", vectors, vectors))
    return vectors / np.maximum(length, 1e-12)[:, None]


def light_directions(points: np.ndarray, lighting: Lighting) -> np.ndarray:
    """(L, N, 3) unit vectors from each point towards each light."""
    return np.stack([_unit_rows(light.position[None, :] - points) for light in lighting.lights])


def visibility(scene, points: np.ndarray, normals: np.ndarray, lighting: Lighting) -> np.ndarray:
    """(L, N) bool: whether each light reaches each point, by shadow rays in an open3d scene.

    Args:
        scene: an ``open3d.t.geometry.RaycastingScene`` holding the occluders.
        points: (N, 3) surface points.
        normals: (N, 3) their outward normals (rays start just above the surface).
        lighting: the lights.
    """
    import open3d as o3d

    if len(points) == 0:
        return np.ones((len(lighting.lights), 0), dtype=bool)
    start = points + SHADOW_RAY_OFFSET_M * normals
    out = np.empty((len(lighting.lights), len(points)), dtype=bool)
    for i, light in enumerate(lighting.lights):
        rays = np.concatenate([start, light.position[None, :] - start], axis=1).astype(np.float32)
        # directions reach the light at t = 1: anything hit before it casts the shadow
        occluded = scene.test_occlusions(o3d.core.Tensor(rays), tnear=0.0, tfar=1.0).numpy()
        out[i] = ~occluded
    return out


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
    """
    view = _unit_rows(-points)
    diffuse = ambient_term(normals, lighting)
    highlight = np.zeros_like(points)
    # normalised Blinn-Phong: a sharper highlight is brighter, its energy stays similar
    gain = specular * (shininess + 8.0) / (8.0 * np.pi)
    glossy = gain > 0
    for light, reaches in zip(lighting.lights, lit):
        to_light = _unit_rows(light.position[None, :] - points)
        cos_in = np.einsum("ij,ij->i", normals, to_light)
        on = reaches & (cos_in > 0)
        diffuse += np.where(on, cos_in, 0.0)[:, None] * light.color[None, :]
        sel = np.flatnonzero(on & glossy)  # the highlight only where it can be non-zero
        if len(sel):
            half = _unit_rows(to_light[sel] + view[sel])
            cos_h = np.clip(np.einsum("ij,ij->i", normals[sel], half), 0.0, 1.0)
            strength = gain[sel] * np.power(cos_h, shininess[sel]) * cos_in[sel]
            highlight[sel] += strength[:, None] * light.color[None, :]
    return albedo * diffuse + highlight


def shadow_ratio(
    points: np.ndarray, normals: np.ndarray, lighting: Lighting, lit: np.ndarray
) -> np.ndarray:
    """(N, 3) how much of a diffuse surface's irradiance survives the shadows in ``lit``.

    Used to darken a background image (whose own lighting is unknown but assumed to be
    ``lighting``) where inserted objects block its lights.
    """
    full = ambient_term(normals, lighting)
    shadowed = full.copy()
    for light, to_light, reaches in zip(lighting.lights, light_directions(points, lighting), lit):
        cos_in = np.clip(np.einsum("ij,ij->i", normals, to_light), 0.0, None)
        contribution = cos_in[:, None] * light.color[None, :]
        full += contribution
        shadowed += np.where(reaches[:, None], contribution, 0.0)
    return shadowed / np.maximum(full, 1e-9)
