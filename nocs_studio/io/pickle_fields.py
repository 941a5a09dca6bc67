"""Validation of the array fields of NOCS results and GT pickles, one clear error per problem.

Shared by ``results`` and ``gt_pickles``: every problem becomes ``DataError(path, problem,
field=name)``. Empty fields may come with any shape (writers store "no detections" as
``np.array([])``) and are reshaped to ``(0, ...)``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

from ..categories import CLASS_NAMES
from ..errors import DataError

_POSE_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
MAX_EXTENT = 100.0
"""Largest NOCS extent accepted (the GT's box has diagonal 1; a fit's extents stay near that)."""
MIN_POSE_SCALE_M = 1e-6
MAX_POSE_SCALE_M = 1e3
"""Pose scales (the box diagonal in metres) outside these are no tabletop object but a broken file."""
MAX_TRANSLATION_M = 1e4
"""An object farther than this from the camera is a broken file (values near 1e300 overflow the IoU)."""


class PickleFields:
    """Typed access to the fields of one unpickled dict.

    Args:
        path: the file the dict came from (for messages).
        data: the unpickled object; must be a dict with string keys.
    """

    def __init__(self, path: str | os.PathLike, data: object):
        self.path = os.fspath(path)
        if not isinstance(data, Mapping):
            raise DataError(self.path, f"expected a dict of fields, got {type(data).__name__}")
        self.data = data

    def error(self, name: str, problem: str) -> DataError:
        return DataError(self.path, problem, field=name)

    def has(self, name: str) -> bool:
        return name in self.data and self.data[name] is not None

    def _array(self, name: str) -> np.ndarray:
        if not self.has(name):
            raise self.error(name, "missing field")
        value = self.data[name]
        try:
            array = np.asarray(value)
        except (ValueError, TypeError) as exc:
            raise self.error(name, f"not an array ({exc})") from None
        if array.dtype == object or not (np.issubdtype(array.dtype, np.number) or array.dtype == bool):
            raise self.error(name, f"expected a numeric array, got dtype {array.dtype}")
        return array

    def _shaped(self, name: str, array: np.ndarray, tail: tuple[int, ...], count: int | None) -> np.ndarray:
        if array.size == 0:
            array = array.reshape((0, *tail))
        want = "(n" + ("".join(f", {t}" for t in tail) if tail else ",") + ")"
        if array.shape[1:] != tail or array.ndim != 1 + len(tail):
            raise self.error(name, f"expected shape {want}, got {array.shape}")
        if count is not None and array.shape[0] != count:
            raise self.error(name, f"has {array.shape[0]} entries, expected {count} (the count of the class ids)")
        return array

    def _finite(self, name: str, array: np.ndarray) -> np.ndarray:
        array = array.astype(np.float64)
        if not np.all(np.isfinite(array)):
            bad = "NaN" if np.any(np.isnan(array)) else "infinite"
            raise self.error(name, f"contains {bad} values")
        return array

    def _integral(self, name: str, array: np.ndarray) -> np.ndarray:
        """int64 copy; float arrays are accepted when every value is a whole number."""
        if array.dtype == bool:
            return array.astype(np.int64)
        if not np.issubdtype(array.dtype, np.integer):
            values = self._finite(name, array)
            if not np.array_equal(values, np.round(values)):
                raise self.error(name, f"expected integers, got non-integral {array.dtype} values")
        return array.astype(np.int64)

    def class_ids(self, name: str) -> np.ndarray:
        """(n,) class ids in 0..6."""
        ids = self._integral(name, self._shaped(name, self._array(name), (), None))
        bad = ids[(ids < 0) | (ids >= len(CLASS_NAMES))]
        if bad.size:
            raise self.error(name, f"class id {bad[0]} outside 0..{len(CLASS_NAMES) - 1}")
        return ids

    def int_vector(self, name: str, count: int, *, default: int | None = None) -> np.ndarray:
        """(count,) integers; ``default`` fills a missing field when given."""
        if not self.has(name) and default is not None:
            return np.full(count, default, dtype=np.int64)
        return self._integral(name, self._shaped(name, self._array(name), (), count))

    def float_vector(self, name: str, count: int) -> np.ndarray:
        """(count,) finite floats."""
        return self._finite(name, self._shaped(name, self._array(name), (), count))

    def boxes(self, name: str, count: int, *, required: bool = True) -> np.ndarray:
        """(count, 4) integer boxes y1, x1, y2, x2; zeros when missing and not ``required``."""
        if not self.has(name) and not required:
            return np.zeros((count, 4), dtype=np.int64)
        return self._integral(name, self._shaped(name, self._array(name), (4,), count))

    def scales(self, name: str, count: int) -> np.ndarray:
        """(count, 3) finite NOCS extents, each in (0, ``MAX_EXTENT``]."""
        scales = self._finite(name, self._shaped(name, self._array(name), (3,), count))
        bad = np.nonzero(np.any((scales <= 0) | (scales > MAX_EXTENT), axis=1))[0]
        if bad.size:
            values = ", ".join(f"{v:g}" for v in scales[bad[0]])
            raise self.error(name, f"entry {bad[0]} is [{values}]: NOCS extents must be positive and at most {MAX_EXTENT:g}")
        return scales

    def poses(self, name: str, count: int) -> np.ndarray:
        """(count, 4, 4) finite poses whose last row is exactly [0, 0, 0, 1]."""
        rts = self._finite(name, self._shaped(name, self._array(name), (4, 4), count))
        bad = np.nonzero(np.any(rts[:, 3, :] != _POSE_LAST_ROW, axis=1))[0]
        if bad.size:
            row = ", ".join(f"{v:g}" for v in rts[bad[0], 3])
            raise self.error(name, f"pose {bad[0]} has last row [{row}], expected exactly [0, 0, 0, 1]")
        # A zero or negative determinant is no rotation times a scale: every error would be NaN.
        det = np.linalg.det(rts[:, :3, :3]) if len(rts) else np.zeros(0)
        bad = np.nonzero(~(det > 0))[0]
        if bad.size:
            raise self.error(name, f"pose {bad[0]} has a rotation block with determinant {det[bad[0]]:.3g} "
                             "(expected s * R with s > 0)")
        scale = np.cbrt(det)
        bad = np.nonzero((scale < MIN_POSE_SCALE_M) | (scale > MAX_POSE_SCALE_M))[0]
        if bad.size:
            raise self.error(name, f"pose {bad[0]} has scale {scale[bad[0]]:.3g} m (expected an object of "
                             f"{MIN_POSE_SCALE_M:g} to {MAX_POSE_SCALE_M:g} m)")
        far = np.linalg.norm(rts[:, :3, 3], axis=1) if len(rts) else np.zeros(0)
        bad = np.nonzero(far > MAX_TRANSLATION_M)[0]
        if bad.size:
            raise self.error(name, f"pose {bad[0]} is {far[bad[0]]:.3g} m from the camera (at most {MAX_TRANSLATION_M:g})")
        return rts

    def text(self, name: str, default: str) -> str:
        """A string field (bytes decoded as UTF-8), or ``default`` when missing."""
        if not self.has(name):
            return default
        value = self.data[name]
        if isinstance(value, bytes):
            value = value.decode("utf-8", errors="replace")
        if isinstance(value, np.ndarray) and value.ndim == 0:
            value = value.item()
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {type(value).__name__}")
        return value

    def image_id(self, name: str, default: int | str) -> int | str:
        """An int or str id (numpy scalars converted), or ``default`` when missing."""
        if not self.has(name):
            return default
        value = self.data[name]
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, bytes):
            value = value.decode("utf-8", errors="replace")
        if isinstance(value, bool) or not isinstance(value, (int, str)):
            raise self.error(name, f"expected an int or a string, got {type(value).__name__}")
        return value


def fix_boxes(boxes: np.ndarray) -> np.ndarray:
    """int32 y1, x1, y2, x2 boxes at least 1 px tall and wide, so that no row is all zeros.

    The public evaluation drops all-zero box rows (its ``trim_zeros``), which would shift every
    later prediction against its score and pose.
    """
    boxes = np.asarray(boxes).reshape(-1, 4).astype(np.int64)
    boxes[:, 2] = np.maximum(boxes[:, 2], boxes[:, 0] + 1)
    boxes[:, 3] = np.maximum(boxes[:, 3], boxes[:, 1] + 1)
    return boxes.astype(np.int32)


def exact_last_row(rts: np.ndarray, *, name: str) -> np.ndarray:
    """(n, 4, 4) float64 copy with the last row set to exactly [0, 0, 0, 1].

    Raises:
        ValueError: a last row that is not [0, 0, 0, 1] up to rounding (1e-9): not a pose.
    """
    rts = np.asarray(rts, dtype=np.float64).reshape(-1, 4, 4).copy()
    if not np.allclose(rts[:, 3, :], _POSE_LAST_ROW, rtol=0.0, atol=1e-9):
        raise ValueError(f"{name}: a pose's last row is not [0, 0, 0, 1]")
    rts[:, 3, :] = _POSE_LAST_ROW
    return rts
