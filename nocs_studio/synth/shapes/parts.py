"""Watertight mesh parts that the shape families are assembled from (metres, y up).

A shape is a list of named ``Part``s. Without a boolean backend (trimesh needs manifold3d for
unions) parts are not merged: they are closed meshes that may overlap, which is exact for
raycasting (the first hit is on the outer surface of the union) but overcounts volume.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import trimesh


@dataclass(frozen=True)
class Part:
    """A closed, outward-oriented triangle mesh with a part name per face.

    Attributes:
        vertices: (V, 3) float64 metres.
        faces: (F, 3) int64, counter-clockwise seen from outside.
        face_names: (F,) part name of each face (e.g. ``"body"``, ``"handle"``).
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_names: np.ndarray

    @classmethod
    def from_trimesh(cls, mesh: trimesh.Trimesh, name: str) -> Part:
        """A part from a watertight trimesh, every face named ``name``; fixes inside-out winding."""
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        part = cls(vertices, faces, np.full(len(faces), name, dtype=object))
        return part.outward()

    def outward(self) -> Part:
        """The same part with faces flipped if its signed volume is negative (inside out)."""
        if _signed_volume(self.vertices, self.faces) < 0:
            return Part(self.vertices, self.faces[:, ::-1].copy(), self.face_names)
        return self

    def transformed(self, matrix: np.ndarray) -> Part:
        """The part moved by a 4x4 rigid transform (winding kept: rotations preserve orientation)."""
        matrix = np.asarray(matrix, dtype=np.float64)
        return Part(self.vertices @ matrix[:3, :3].T + matrix[:3, 3], self.faces, self.face_names)


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    tri = vertices[faces]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def lathe(profile: np.ndarray, segment_names: list[str] | str, *, sections: int = 48) -> Part:
    """A solid of revolution about the y axis from a (radius, height) profile.

    Written here rather than with ``trimesh.creation.revolve`` because each profile segment needs
    its own part name (a can's lid, a lens' glass), which the revolved faces do not record, and
    the profile's end points on the axis become single pole vertices (no degenerate faces).

    Args:
        profile: (N, 2) points (r, y); the first and last must lie on the axis (r = 0), all
            others off it, so that the surface is closed.
        segment_names: the part name of each of the N - 1 profile segments, or one for all.
        sections: vertices per ring.

    Returns:
        The closed, outward-oriented part.
    """
    profile = np.asarray(profile, dtype=np.float64)
    n = len(profile)
    if n < 3 or profile[0, 0] != 0.0 or profile[-1, 0] != 0.0 or np.any(profile[1:-1, 0] <= 0):
        raise ValueError("a lathe profile needs >= 3 points, the two ends on the axis (r = 0), the rest off it")
    names = [segment_names] * (n - 1) if isinstance(segment_names, str) else list(segment_names)
    if len(names) != n - 1:
        raise ValueError(f"{len(names)} segment names for {n - 1} profile segments")
    angles = 2.0 * np.pi * np.arange(sections) / sections
    ring_r = profile[1:-1, 0]
    rings = np.stack([
        np.outer(ring_r, np.cos(angles)),
        np.repeat(profile[1:-1, 1:2], sections, axis=1),
        np.outer(ring_r, np.sin(angles)),
    ], axis=-1).reshape(-1, 3)
    bottom, top = len(rings), len(rings) + 1
    vertices = np.vstack([rings, [[0.0, profile[0, 1], 0.0], [0.0, profile[-1, 1], 0.0]]])
    j = np.arange(sections)
    j_next = (j + 1) % sections
    # per ring band: the triangles (a, c, b) of every section, then (b, c, d); all bands at once
    base = (np.arange(n - 3) * sections)[:, None]
    a, b = base + j, base + j_next
    c, d = a + sections, b + sections
    bands = np.stack([np.stack([a, c, b], axis=-1), np.stack([b, c, d], axis=-1)], axis=1).reshape(-1, 3)
    last = (n - 3) * sections
    faces = np.vstack([
        np.stack([np.full(sections, bottom), j, j_next], axis=1),
        bands,
        np.stack([np.full(sections, top), last + j_next, last + j], axis=1),
    ])
    face_names = np.empty(len(faces), dtype=object)
    face_names[:sections] = names[0]
    face_names[sections : sections + len(bands)] = np.repeat(np.array(names[1:-1], dtype=object), 2 * sections)
    face_names[sections + len(bands) :] = names[-1]
    return Part(vertices, faces.astype(np.int64), face_names).outward()


def tube(path: np.ndarray, half_widths: tuple[float, float], name: str, *, sections: int = 16) -> Part:
    """An elliptical tube swept along a planar path in the x-y plane, with flat end caps.

    ``trimesh.creation.sweep_polygon`` needs shapely, which is not a dependency; a planar path
    only needs the in-plane normal and the constant z binormal, so the sweep is a few lines.

    Args:
        path: (N, 3) points with z constant, N >= 2.
        half_widths: half the tube's width in the path's plane and along z.
        name: the part name of every face.
        sections: vertices around the tube.
    """
    path = np.asarray(path, dtype=np.float64)
    tangent = np.gradient(path, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    binormal = np.array([0.0, 0.0, 1.0])
    normal = np.cross(binormal, tangent)
    angles = 2.0 * np.pi * np.arange(sections) / sections
    offsets = (
        half_widths[0] * np.cos(angles)[None, :, None] * normal[:, None, :]
        + half_widths[1] * np.sin(angles)[None, :, None] * binormal[None, None, :]
    )
    rings = (path[:, None, :] + offsets).reshape(-1, 3)
    n = len(path)
    start, end = len(rings), len(rings) + 1
    vertices = np.vstack([rings, path[0], path[-1]])
    j = np.arange(sections)
    j_next = (j + 1) % sections
    faces = [np.stack([np.full(sections, start), j_next, j], axis=1)]
    for ring in range(n - 1):
        a, b = ring * sections + j, ring * sections + j_next
        faces.append(np.stack([a, b, a + sections], axis=1))
        faces.append(np.stack([b, b + sections, a + sections], axis=1))
    last = (n - 1) * sections
    faces.append(np.stack([np.full(sections, end), last + j, last + j_next], axis=1))
    faces = np.vstack(faces).astype(np.int64)
    return Part(vertices, faces, np.full(len(faces), name, dtype=object)).outward()


@lru_cache(maxsize=None)
def _template(kind: str, sections: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """trimesh's unit box ([0, 1]^3) or unit cylinder (radius 1, height 1, axis z), outward,
    as read-only (vertices, faces): built once, then scaled per part. A ``trimesh.Trimesh`` per
    part cost ~1.5 ms, most of a cold shape's build (a camera has 10 boxes)."""
    if kind == "box":
        mesh = trimesh.creation.box(bounds=[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    else:
        mesh = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=sections)
    part = Part.from_trimesh(mesh, kind)
    for array in (part.vertices, part.faces):
        array.setflags(write=False)
    return part.vertices, part.faces


def _scaled(kind: str, scale: np.ndarray, offset: np.ndarray, name: str, sections: int = 0) -> Part:
    """The template ``kind`` scaled per axis (all scales positive: winding kept) and moved."""
    vertices, faces = _template(kind, sections)
    return Part(vertices * scale + offset, faces, np.full(len(faces), name, dtype=object))


def box(bounds_min: np.ndarray, bounds_max: np.ndarray, name: str) -> Part:
    """An axis-aligned box between two corners."""
    lo, hi = np.asarray(bounds_min, dtype=np.float64), np.asarray(bounds_max, dtype=np.float64)
    return _scaled("box", hi - lo, lo, name)


def oriented_box(center: np.ndarray, axes: np.ndarray, extents: np.ndarray, name: str) -> Part:
    """A box of ``extents`` along the columns of the rotation ``axes``, centred at ``center``."""
    matrix = np.eye(4)
    matrix[:3, :3] = np.asarray(axes, dtype=np.float64)
    matrix[:3, 3] = np.asarray(center, dtype=np.float64)
    extents = np.asarray(extents, dtype=np.float64)
    return _scaled("box", extents, -extents / 2.0, name).transformed(matrix)


def _cylinder(radius: float, length: float, name: str, sections: int, matrix: np.ndarray) -> Part:
    return _scaled("cylinder", np.array([radius, radius, length], dtype=np.float64), np.zeros(3), name, sections).transformed(matrix)


def cylinder_x(center: np.ndarray, radius: float, length: float, name: str, *, sections: int = 32) -> Part:
    """A cylinder with its axis along x."""
    matrix = np.eye(4)
    matrix[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]  # maps the cylinder's z axis to x
    matrix[:3, 3] = center
    return _cylinder(radius, length, name, sections, matrix)


def cylinder_y(center: np.ndarray, radius: float, height: float, name: str, *, sections: int = 32) -> Part:
    """A cylinder with its axis along y (upright)."""
    matrix = np.eye(4)
    matrix[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]  # maps the cylinder's z axis to y
    matrix[:3, 3] = center
    return _cylinder(radius, height, name, sections, matrix)


def cylinder_between(start: np.ndarray, end: np.ndarray, radius: float, name: str, *, sections: int = 24) -> Part:
    """A cylinder of ``radius`` whose axis runs from ``start`` to ``end`` (a robot arm's link)."""
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    axis = end - start
    length = float(np.linalg.norm(axis))
    z = axis / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    matrix = np.eye(4)
    matrix[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)  # a rotation (det +1): winding kept
    matrix[:3, 3] = (start + end) / 2.0
    return _cylinder(radius, length, name, sections, matrix)


Y_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
"""Rotation by +90 deg about x: maps +y to +z (a lathe's axis to a lens' axis)."""


def rounded_profile_corner(corner: np.ndarray, before: np.ndarray, after: np.ndarray, radius: float, *, steps: int = 4) -> np.ndarray:
    """Points replacing a profile corner by a circular-ish fillet between its two segments.

    Args:
        corner: the (r, y) corner point.
        before: the previous profile point (the fillet starts ``radius`` from the corner towards it).
        after: the next profile point.
        radius: distance of the fillet's ends from the corner (clipped to half of each segment).
        steps: points on the fillet.

    Returns:
        (steps, 2) points: a quadratic Bezier from the first end, pulled by the corner, to the second.
    """
    corner, before, after = (np.asarray(p, dtype=np.float64) for p in (corner, before, after))
    to_before, to_after = before - corner, after - corner
    d_before = min(radius, 0.5 * np.linalg.norm(to_before))
    d_after = min(radius, 0.5 * np.linalg.norm(to_after))
    p0 = corner + to_before / np.linalg.norm(to_before) * d_before
    p2 = corner + to_after / np.linalg.norm(to_after) * d_after
    t = np.linspace(0.0, 1.0, steps)[:, None]
    return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * corner + t**2 * p2
