"""Distractors (class 0): everyday clutter that is not one of the six categories."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from .parts import Part, box

DISTRACTOR_KINDS = ("box", "book", "phone", "sphere", "torus", "blob")


def _box(rng: np.random.Generator) -> list[Part]:
    size = np.sort(rng.uniform(0.04, 0.22, size=3))
    size = rng.permutation(size) if rng.random() < 0.5 else size[[1, 0, 2]]  # mostly lying flat
    return [box(-size / 2 + [0, size[1] / 2, 0], size / 2 + [0, size[1] / 2, 0], "box")]


def _book(rng: np.random.Generator) -> list[Part]:
    width, length = rng.uniform(0.12, 0.22), rng.uniform(0.17, 0.30)
    thickness = rng.uniform(0.01, 0.05)
    board = rng.uniform(0.0015, 0.003)
    inset = rng.uniform(0.002, 0.004)
    hw, hl = width / 2, length / 2
    return [
        box([-hw, 0.0, -hl], [hw, board, hl], "cover"),
        box([-hw, thickness - board, -hl], [hw, thickness, hl], "cover"),
        box([-hw, 0.0, -hl], [-hw + board, thickness, hl], "cover"),  # the spine
        box([-hw + board * 0.5, board * 0.5, -hl + inset], [hw - inset, thickness - board * 0.5, hl - inset], "pages"),
    ]


def _phone(rng: np.random.Generator) -> list[Part]:
    width, length = rng.uniform(0.062, 0.08), rng.uniform(0.13, 0.165)
    thickness = rng.uniform(0.007, 0.011)
    bezel = rng.uniform(0.002, 0.006)
    hw, hl = width / 2, length / 2
    return [
        box([-hw, 0.0, -hl], [hw, thickness, hl], "case"),
        box([-hw + bezel, thickness - 0.0005, -hl + bezel * 1.5], [hw - bezel, thickness + 0.0003, hl - bezel * 1.5], "screen"),
    ]


def _sphere(rng: np.random.Generator) -> list[Part]:
    radius = rng.uniform(0.025, 0.08)
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    mesh.apply_translation([0.0, radius, 0.0])
    return [Part.from_trimesh(mesh, "ball")]


def _torus(rng: np.random.Generator) -> list[Part]:
    major = rng.uniform(0.03, 0.08)
    minor = major * rng.uniform(0.2, 0.45)
    mesh = trimesh.creation.torus(major, minor, major_sections=40, minor_sections=16)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # ring axis z -> y: lies flat
    mesh.apply_translation([0.0, minor, 0.0])
    return [Part.from_trimesh(mesh, "ring")]


def _blob(rng: np.random.Generator) -> list[Part]:
    """A smooth lumpy stone: an icosphere displaced along its radius by a few random waves."""
    radius = rng.uniform(0.03, 0.08)
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    directions = np.asarray(mesh.vertices)
    waves = rng.normal(size=(5, 3)) * rng.uniform(1.0, 3.0, size=(5, 1))
    phases = rng.uniform(0, 2 * np.pi, size=5)
    amplitude = rng.uniform(0.04, 0.1, size=5)
    bumps = (amplitude * np.cos(directions @ waves.T + phases)).sum(axis=1)
    stretch = rng.uniform(0.7, 1.3, size=3)
    vertices = directions * (1.0 + np.clip(bumps, -0.4, 0.6))[:, None] * stretch * radius
    vertices[:, 1] -= vertices[:, 1].min()
    return [Part(vertices, np.asarray(mesh.faces, dtype=np.int64), np.full(len(mesh.faces), "blob", dtype=object)).outward()]


DISTRACTOR_BUILDERS: dict[str, Callable[[np.random.Generator], list[Part]]] = {
    "box": _box,
    "book": _book,
    "phone": _phone,
    "sphere": _sphere,
    "torus": _torus,
    "blob": _blob,
}
