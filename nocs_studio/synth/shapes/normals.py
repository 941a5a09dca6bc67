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
    area2 = np.sqrt(np.einsum("ij,ij->i", cross, cross))
    face_normal = cross / np.maximum(area2, 1e-300)[:, None]
    corner_vertex = faces.ravel()
    corner_face = np.repeat(np.arange(len(faces)), 3)
    count = len(vertices)

    # area-weighted vertex normals (|cross| is twice a face's area)
    corner_cross = np.repeat(cross, 3, axis=0)
    summed = np.stack([np.bincount(corner_vertex, weights=corner_cross[:, k], minlength=count) for k in range(3)], axis=1)
    length = np.sqrt(np.einsum("ij,ij->i", summed, summed))
    vertex_normal = summed / np.maximum(length, 1e-300)[:, None]
    # faces all within half the crease angle of their vertex's normal bend less than the crease
    # angle from each other: every corner there takes the vertex normal (most of a lathe)
    cos_to_vertex = np.einsum("ij,ij->i", np.take(face_normal, corner_face, axis=0), np.take(vertex_normal, corner_vertex, axis=0))
    worst = np.ones(count)
    np.minimum.at(worst, corner_vertex, cos_to_vertex)  # per vertex, its most bent face
    smooth = (worst >= np.cos(np.radians(crease_deg / 2.0))) & (length > 0)
    normals = np.take(vertex_normal, corner_vertex, axis=0)

    # the other corners: every (corner, face around the corner's vertex) pair as one sparse
    # product, corners x vertices times vertices x faces, in C (~3x faster than numpy lists)
    rough = np.flatnonzero(~smooth[corner_vertex])
    if len(rough):
        corner_rows = csr_matrix((np.ones(len(rough)), (np.arange(len(rough)), corner_vertex[rough])), shape=(len(rough), count))
        vertex_face = csr_matrix((np.ones(len(corner_vertex)), (corner_vertex, corner_face)), shape=(count, len(faces)))
        pairs = (corner_rows @ vertex_face).tocsr()
        neighbour = pairs.indices
        own = np.repeat(corner_face[rough], np.diff(pairs.indptr))
        # np.take gathers rows ~10x faster than fancy indexing (numpy loops per element of a row)
        bend_ok = np.einsum("ij,ij->i", np.take(face_normal, own, axis=0), np.take(face_normal, neighbour, axis=0)) >= np.cos(np.radians(crease_deg))
        pairs.data = np.take(area2, neighbour) * bend_ok
        mean = pairs @ face_normal
        size = np.sqrt(np.einsum("ij,ij->i", mean, mean))[:, None]
        normals[rough] = np.where(size > 0, mean / np.maximum(size, 1e-300), face_normal[corner_face[rough]])
    return normals.reshape(len(faces), 3, 3)
