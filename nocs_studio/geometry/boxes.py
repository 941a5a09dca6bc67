"""3D bounding boxes of NOCS objects."""

from __future__ import annotations

import numpy as np

from .transforms import transform_points

_CORNER_SIGNS = np.array([
    [+1, +1, +1], [+1, +1, -1], [-1, +1, +1], [-1, +1, -1],
    [+1, -1, +1], [+1, -1, -1], [-1, -1, +1], [-1, -1, -1],
], dtype=np.float64)
"""Corner order of the public NOCS code's boxes (top face first); the 2019 IoU depends on it."""

BOX_EDGES = np.array([
    [0, 1], [1, 3], [3, 2], [2, 0],   # top (+y)
    [4, 5], [5, 7], [7, 6], [6, 4],   # bottom (-y)
    [0, 4], [1, 5], [2, 6], [3, 7],   # verticals
])
"""Corner index pairs of the 12 box edges, for drawing."""


def box_corners(extents: np.ndarray) -> np.ndarray:
    """(8, 3) corners of the box of ``extents`` (3,) centred at the origin (or (..., 8, 3))."""
    extents = np.asarray(extents, dtype=np.float64)
    return _CORNER_SIGNS * (extents[..., None, :] / 2.0)


def posed_box_corners(rt: np.ndarray, extents: np.ndarray) -> np.ndarray:
    """(8, 3) camera-frame corners of a NOCS box ``extents`` posed by the 4x4 ``rt`` (batches too)."""
    return transform_points(rt, box_corners(extents))
