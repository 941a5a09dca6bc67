"""Per-frame camera poses of a sequence folder: ``poses.txt``.

One camera-to-world 4x4 per frame, 16 numbers per line (row-major), in frame number order
(line k is frame ``%04d`` = k); four lines of four numbers per frame are read too; ``#``
starts a comment. The camera frame is OpenCV's (x right,
y down, z forward), units are metres; the world frame is the sequence's own (for generated
sequences: z up, the floor at z = 0). The same file (and format) as the viewer's RGB-D folders.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import DataError
from .atomic import atomic_write_text
from .text import read_text

POSES_FILE = "poses.txt"
_HEADER = "# camera-to-world 4x4 per frame, row-major; OpenCV camera axes (x right, y down, z forward), metres\n"


def read_camera_poses(path: str | os.PathLike) -> np.ndarray:
    """(N, 4, 4) camera-to-world poses from a ``poses.txt``.

    Raises:
        DataError: unreadable file, not 16 numbers per line, non-finite values, or a last row
            other than [0, 0, 0, 1].
    """
    path = Path(path)
    text = read_text(path)
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            raise DataError(path, f"line {number}: expected 16 numbers, got {line!r}") from None
        if len(values) not in (4, 16) or (rows and len(values) != len(rows[0][1])):
            raise DataError(path, f"line {number}: expected 16 numbers (a row-major 4x4) or 4 (one row of it) "
                            f"like the other lines, got {len(values)}")
        rows.append((number, values))
    if rows and len(rows[0][1]) == 4 and len(rows) % 4:
        raise DataError(path, f"{len(rows)} lines of 4 numbers do not make whole 4x4 poses")
    poses = np.array([values for _, values in rows], dtype=np.float64).reshape(-1, 4, 4)
    if not np.all(np.isfinite(poses)):
        raise DataError(path, "non-finite value in a pose")
    bad = np.nonzero(np.abs(poses[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) > 1e-9)[0]
    if len(bad):
        raise DataError(path, f"pose {int(bad[0])}: last row must be 0 0 0 1")
    return poses


def write_camera_poses(path: str | os.PathLike, camera_to_world: np.ndarray) -> None:
    """Write (N, 4, 4) camera-to-world poses as a ``poses.txt`` (atomically, full float precision)."""
    poses = np.asarray(camera_to_world, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or not np.all(np.isfinite(poses)):
        raise ValueError(f"camera_to_world must be finite (N, 4, 4), got shape {poses.shape}")
    lines = (" ".join(repr(float(v)) for v in pose.reshape(-1)) for pose in poses)
    atomic_write_text(path, _HEADER + "".join(f"{line}\n" for line in lines))
