"""Procedural solid textures: scalar fields in [0, 1] evaluated at 3D points.

Solid textures need no UV maps: an object is textured in its NOCS coordinates (so the texture
sticks to it under any pose) and a table in world coordinates. Each function maps (N, 3) points
to (N,) values; materials blend two colours with them. Printed patterns (dot grids, fiducial
markers, photographs) are flat: they are laid on the plane that a surface faces most
(``planar_coordinates``, from its normals), as a print on a box's faces is.
"""

from __future__ import annotations

import numpy as np

PATTERNS = ("plain", "stripes", "checker", "noise", "wood", "grid", "speckle", "dots", "markers")


def _lattice_hash(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """A repeatable pseudo-random value in [0, 1) per integer lattice point (a 32-bit integer mix)."""
    return _mix(_axis_term(ix, 73856093) ^ _axis_term(iy, 19349663) ^ _axis_term(iz, 83492791), seed)


def _axis_term(i: np.ndarray, prime: int) -> np.ndarray:
    """``i * prime`` modulo 2**32 as uint32: the mix keeps only the low 32 bits of every step,
    which wrapping 32-bit arithmetic gives exactly, on half the memory of int64 and without masks."""
    return np.asarray(i).astype(np.int64).astype(np.uint32) * np.uint32(prime)


def _seed_term(seed: int) -> np.uint32:
    """The 32-bit word that ``_mix`` xors into a hash for ``seed``."""
    return np.uint32((int(seed) * 2654435761) & 0xFFFFFFFF)


def _mix(h: np.ndarray, seed: int) -> np.ndarray:
    """The second half of ``_lattice_hash``: the seeded 32-bit mix of the combined (uint32) coordinates."""
    return _scramble(h ^ _seed_term(seed))


def _scramble(h: np.ndarray) -> np.ndarray:
    """``_mix`` after its seed is xor-ed in: the avalanche steps, as a value in [0, 1)."""
    h = (h ^ (h >> np.uint32(16))) * np.uint32(0x45D9F3B)
    h = (h ^ (h >> np.uint32(16))) * np.uint32(0x45D9F3B)
    h ^= h >> np.uint32(16)
    value = (h & np.uint32(0xFFFFFF)).astype(np.float64)
    value *= 2.0**-24  # exactly the division by 2**24 (a power of two)
    return value


def value_noise(points: np.ndarray, frequency: float, *, seed: int = 0, octaves: int = 1) -> np.ndarray:
    """Smooth fractal value noise in [0, 1] (trilinear, smoothstep-faded lattice values)."""
    points = np.asarray(points, dtype=np.float64)
    total = np.zeros(len(points))
    weight_sum = 0.0
    for octave in range(octaves):
        p = points * (frequency * 2.0**octave)
        cell = np.floor(p)
        f = p - cell
        f = f * f * (3.0 - 2.0 * f)
        ix, iy, iz = (cell[:, k].astype(np.int64) for k in range(3))
        # the per-axis terms of the lattice hash, once per side of the cell (not per corner)
        hx = [_axis_term(ix + d, 73856093) for d in (0, 1)]
        hy = [_axis_term(iy + d, 19349663) for d in (0, 1)]
        # the seed is xor-ed into the z terms (2 arrays) instead of into each corner's hash (8)
        seed_term = _seed_term(seed + octave)
        hz = [_axis_term(iz + d, 83492791) ^ seed_term for d in (0, 1)]
        value = np.zeros(len(points))
        for dx in (0, 1):
            wx = f[:, 0] if dx else 1.0 - f[:, 0]
            for dy in (0, 1):
                wxy = wx * (f[:, 1] if dy else 1.0 - f[:, 1])
                hxy = hx[dx] ^ hy[dy]
                for dz in (0, 1):
                    wz = f[:, 2] if dz else 1.0 - f[:, 2]
                    value += wxy * wz * _scramble(hxy ^ hz[dz])
        weight = 0.5**octave
        total += weight * value
        weight_sum += weight
    return total / weight_sum


def stripes(points: np.ndarray, frequency: float, *, axis: int = 1, duty: float = 0.5) -> np.ndarray:
    """Hard bands across ``axis``: 1 inside a band, 0 between."""
    return (np.mod(np.asarray(points)[:, axis] * frequency, 1.0) < duty).astype(np.float64)


def checker(points: np.ndarray, frequency: float) -> np.ndarray:
    """A 3D checkerboard of cells 1 / ``frequency`` wide."""
    cells = np.floor(np.asarray(points) * frequency).astype(np.int64).sum(axis=1)
    return (cells & 1).astype(np.float64)


def grid(points: np.ndarray, frequency: float, *, line: float = 0.15, axes: tuple[int, int] = (0, 2)) -> np.ndarray:
    """Grid lines (1) between square cells (0) in the plane of ``axes``, e.g. the gaps between keys."""
    p = np.asarray(points)
    a = np.mod(p[:, axes[0]] * frequency, 1.0) < line
    b = np.mod(p[:, axes[1]] * frequency, 1.0) < line
    return (a | b).astype(np.float64)


def wood(points: np.ndarray, frequency: float, *, seed: int = 0, axis: int = 1) -> np.ndarray:
    """Growth rings around a line along ``axis`` through the origin, wobbled by noise."""
    p = np.asarray(points, dtype=np.float64)
    others = [k for k in range(3) if k != axis]
    radius = np.hypot(p[:, others[0]], p[:, others[1]] * 0.7)
    wobble = value_noise(p * [1.0, 0.15, 1.0] if axis == 1 else p, frequency * 0.5, seed=seed, octaves=2)
    rings = np.mod(radius * frequency + 2.0 * wobble, 1.0)
    grain = value_noise(p * 40.0, frequency, seed=seed + 7)
    return np.clip(0.75 * rings**3 + 0.25 * grain, 0.0, 1.0)


def speckle(points: np.ndarray, frequency: float, *, seed: int = 0, density: float = 0.25) -> np.ndarray:
    """Scattered dots: 1 where high-frequency noise exceeds a threshold (terrazzo, spotted glaze)."""
    return (value_noise(points, frequency, seed=seed) > 1.0 - density).astype(np.float64)


def planar_coordinates(points: np.ndarray, normals: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) coordinates of (N, 3) points on the axis plane their (N, 3) normals face most.

    A face whose normal is closest to axis k is printed in the plane of the two other axes
    (x faces: (z, y), y faces: (x, z), z faces: (x, y)), so a box's six faces each carry an
    undistorted print. Without normals every point uses the y faces' plane (x, z).
    """
    p = np.asarray(points, dtype=np.float64)
    if normals is None:
        return p[:, 0], p[:, 2]
    axis = np.argmax(np.abs(np.asarray(normals)), axis=1)
    u = np.where(axis == 0, p[:, 2], p[:, 0])
    v = np.where(axis == 1, p[:, 2], p[:, 1])
    return u, v


def dots(points: np.ndarray, frequency: float, *, normals: np.ndarray | None = None, radius: float = 0.3) -> np.ndarray:
    """A square grid of round dots (1), ``frequency`` per unit, ``radius`` cells wide, on the
    faces' planes (calibration boards, dot-pattern fiducials)."""
    u, v = planar_coordinates(points, normals)
    du = np.mod(u * frequency, 1.0) - 0.5
    dv = np.mod(v * frequency, 1.0) - 0.5
    return (du * du + dv * dv < radius * radius).astype(np.float64)


MARKER_CELLS = 8
"""Cells across a fiducial tile: a white margin, a black border, then 4 x 4 random bits."""


def markers(points: np.ndarray, frequency: float, *, normals: np.ndarray | None = None, seed: int = 0) -> np.ndarray:
    """Tiles of ArUco-like square markers (1: black) ``frequency`` per unit on the faces' planes:
    per tile a white margin cell, a black border cell and 4 x 4 random bits (each tile its own)."""
    u, v = planar_coordinates(points, normals)
    cu = np.floor(u * frequency * MARKER_CELLS).astype(np.int64)
    cv = np.floor(v * frequency * MARKER_CELLS).astype(np.int64)
    tu, iu = np.divmod(cu, MARKER_CELLS)
    tv, iv = np.divmod(cv, MARKER_CELLS)
    edge = MARKER_CELLS - 1
    margin = (iu == 0) | (iu == edge) | (iv == 0) | (iv == edge)
    border = ~margin & ((iu == 1) | (iu == edge - 1) | (iv == 1) | (iv == edge - 1))
    bit = _lattice_hash(tu, tv, iu * MARKER_CELLS + iv, seed) < 0.5
    return np.where(margin, 0.0, np.where(border, 1.0, bit.astype(np.float64)))


def pattern_values(pattern: str, points: np.ndarray, frequency: float, *, seed: int = 0, normals: np.ndarray | None = None) -> np.ndarray:
    """Evaluate one of ``PATTERNS`` at ``points``; ``plain`` is 0 everywhere.

    ``normals`` (N, 3) orient the flat prints (``dots``, ``markers``; see ``planar_coordinates``).
    """
    if pattern == "plain":
        return np.zeros(len(points))
    if pattern == "stripes":
        return stripes(points, frequency)
    if pattern == "checker":
        return checker(points, frequency)
    if pattern == "noise":
        return value_noise(points, frequency, seed=seed, octaves=3)
    if pattern == "wood":
        return wood(points, frequency, seed=seed)
    if pattern == "grid":
        return grid(points, frequency)
    if pattern == "speckle":
        return speckle(points, frequency, seed=seed)
    if pattern == "dots":
        return dots(points, frequency, normals=normals)
    if pattern == "markers":
        return markers(points, frequency, normals=normals, seed=seed)
    raise ValueError(f"unknown pattern {pattern!r} (choose from {', '.join(PATTERNS)})")
