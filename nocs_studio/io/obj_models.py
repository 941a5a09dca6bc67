"""Object model extents from the public ``obj_models`` folder.

- CAMERA (ShapeNet) models: ``obj_models/{train,val}/<synset>/<model_id>/bbox.txt`` with two rows,
  the max and the min corner (x y z) of the model's box; extents = max - min.
- REAL instances: ``obj_models/real_{train,test}/<name>.txt`` with the 3 metric extents.

For ground truth the NOCS box extents (``scales``) are these extents divided by their norm.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import DataError
from .atomic import atomic_write_text
from .meta import MetaLine
from .text import read_text


def _read_numbers(path: Path) -> list[list[float]]:
    text = read_text(path)
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            raise DataError(path, f"line {number}: expected numbers, got {line.strip()!r}") from None
        if not all(np.isfinite(values)):
            raise DataError(path, f"line {number}: non-finite value")
        rows.append(values)
    return rows


def read_bbox_extents(path: str | os.PathLike) -> np.ndarray:
    """(3,) extents (max - min) from a CAMERA model's ``bbox.txt`` (rows: max xyz, min xyz).

    Raises:
        DataError: missing file, not two rows of three numbers, or max < min on an axis.
    """
    path = Path(path)
    rows = _read_numbers(path)
    if len(rows) != 2 or any(len(row) != 3 for row in rows):
        raise DataError(path, "expected two rows of three numbers (max xyz, min xyz)")
    extents = np.array(rows[0]) - np.array(rows[1])
    if np.any(extents < 0) or not np.any(extents > 0):
        raise DataError(path, f"first row must be the max corner and the second the min, got extents {extents}")
    return extents


def write_bbox_extents(path: str | os.PathLike, extents: np.ndarray) -> None:
    """Write ``bbox.txt`` for a box of ``extents`` (3,) centred at the origin (max row, then min)."""
    half = np.asarray(extents, dtype=np.float64).reshape(3) / 2.0
    if np.any(half < 0) or not np.all(np.isfinite(half)):
        raise ValueError(f"extents must be finite and non-negative, got {extents}")
    atomic_write_text(path, "".join(" ".join(f"{v:.9g}" for v in row) + "\n" for row in (half, -half)))


def read_real_extents(path: str | os.PathLike) -> np.ndarray:
    """(3,) metric extents from a REAL instance's ``<name>.txt`` (three numbers, any whitespace)."""
    path = Path(path)
    values = [v for row in _read_numbers(path) for v in row]
    if len(values) != 3:
        raise DataError(path, f"expected 3 extents, got {len(values)} numbers")
    extents = np.array(values)
    if np.any(extents < 0) or not np.any(extents > 0):
        raise DataError(path, f"extents must be non-negative and not all zero, got {extents}")
    return extents


def write_real_extents(path: str | os.PathLike, extents: np.ndarray) -> None:
    """Write a REAL instance's ``<name>.txt``: its three metric extents on one line."""
    extents = np.asarray(extents, dtype=np.float64).reshape(3)
    if np.any(extents < 0) or not np.all(np.isfinite(extents)):
        raise ValueError(f"extents must be finite and non-negative, got {extents}")
    atomic_write_text(path, " ".join(f"{v:.9g}" for v in extents) + "\n")


def normalized_extents(extents: np.ndarray) -> np.ndarray:
    """NOCS box extents: ``extents`` scaled to unit norm (the GT convention ||scales|| = 1)."""
    extents = np.asarray(extents, dtype=np.float64)
    return extents / np.linalg.norm(extents)


def model_extents_path(obj_models_dir: str | os.PathLike, line: MetaLine, *, split: str) -> Path:
    """Where the extents of a meta line's model live.

    Args:
        obj_models_dir: the ``obj_models`` folder.
        line: the instance's meta line (CAMERA lines have a synset id, REAL lines do not).
        split: the data split the frame belongs to (``train``/``val`` for CAMERA,
            ``train``/``test`` for REAL).
    """
    root = Path(obj_models_dir)
    if line.synset_id is not None:
        return root / split / line.synset_id / line.model_id / "bbox.txt"
    return root / f"real_{split}" / f"{line.model_id}.txt"


def find_model_extents(obj_models_dir: str | os.PathLike, line: MetaLine, *, split: str) -> np.ndarray | None:
    """Unit-norm NOCS extents of the meta line's model, or None when its file does not exist.

    Raises:
        DataError: the file exists but is malformed.
    """
    path = model_extents_path(obj_models_dir, line, split=split)
    if not path.is_file():
        return None
    extents = read_bbox_extents(path) if line.synset_id is not None else read_real_extents(path)
    return normalized_extents(extents)
