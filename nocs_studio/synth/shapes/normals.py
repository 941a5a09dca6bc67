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
    from scipy.sparse import csr_matrix

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    face_normal = cross / np.maximum(area2, 1e-300)[:, None]

    # every (corner, face around the corner's vertex) pair as one sparse product, corners x
    # vertices times vertices x faces, in C: ~3x faster than listing the pairs with numpy
    corners = faces.size
    corner_face = np.repeat(np.arange(len(faces)), 3)
    ones = np.ones(corners)
    corner_vertex = csr_matrix((ones, (np.arange(corners), faces.ravel())), shape=(corners, len(vertices)))
    vertex_face = csr_matrix((ones, (faces.ravel(), corner_face)), shape=(len(vertices), len(faces)))
    pairs = (corner_vertex @ vertex_face).tocsr()
    neighbour = pairs.indices
    own = np.repeat(corner_face, np.diff(pairs.indptr))
    # np.take gathers rows ~10x faster than fancy indexing (numpy loops per element of a row)
    bend_ok = np.einsum("ij,ij->i", np.take(face_normal, own, axis=0), np.take(face_normal, neighbour, axis=0)) >= np.cos(np.radians(crease_deg))
    pairs.data = np.take(area2, neighbour) * bend_ok
    normals = pairs @ face_normal
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(length > 0, normals / np.maximum(length, 1e-300), face_normal[corner_face])
    return normals.reshape(len(faces), 3, 3)
