"""Shading normals per face corner: smooth across gentle bends, sharp across creases."""

from __future__ import annotations

import numpy as np

CREASE_ANGLE_DEG = 35.0
"""Faces meeting at a larger angle than this keep a sharp edge (box edges, a can's rim)."""


def crease_normals(vertices: np.ndarray, faces: np.ndarray, *, crease_deg: float = CREASE_ANGLE_DEG) -> np.ndarray:
    """(F, 3, 3) unit normals at each face corner.

    A corner's normal is the area-weighted mean of the normals of the faces around its vertex
    that bend less than ``crease_deg`` from its own face: lathe surfaces shade smoothly, boxes
    stay flat. (trimesh's ``smooth_shaded`` does the same by splitting vertices, which would
    change the mesh that the NOCS labels and watertightness refer to.)
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    face_normal = cross / np.maximum(area2, 1e-300)[:, None]

    corner_vertex = faces.ravel()
    corner_face = np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(corner_vertex, kind="stable")
    sorted_faces = corner_face[order]
    counts = np.bincount(corner_vertex, minlength=len(vertices))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    # every (corner, face sharing the corner's vertex) pair, without a Python loop
    per_corner = counts[corner_vertex]
    corner_of_pair = np.repeat(np.arange(len(corner_vertex)), per_corner)
    first = np.repeat(starts[corner_vertex], per_corner)
    within = np.arange(len(corner_of_pair)) - np.repeat(np.cumsum(per_corner) - per_corner, per_corner)
    neighbour = sorted_faces[first + within]
    own = corner_face[corner_of_pair]
    # np.take gathers rows ~10x faster than fancy indexing (numpy loops per element of a row)
    neighbour_normal = np.take(face_normal, neighbour, axis=0)
    bend_ok = np.einsum("ij,ij->i", np.take(face_normal, own, axis=0), neighbour_normal) >= np.cos(np.radians(crease_deg))
    weight = np.take(area2, neighbour) * bend_ok
    normals = np.zeros((len(corner_vertex), 3))
    for k in range(3):
        normals[:, k] = np.bincount(corner_of_pair, weights=weight * neighbour_normal[:, k], minlength=len(corner_vertex))
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(length > 0, normals / np.maximum(length, 1e-300), face_normal[corner_face])
    return normals.reshape(len(faces), 3, 3)
