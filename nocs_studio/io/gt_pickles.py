"""Ground-truth pose pickles in the public ``gts`` layout.

One pickle per frame: ``gts/<gt split>/results_<gt split>_<folder>_<frame>.pkl``, e.g.
``gts/val/results_val_00000_0000.pkl`` (CAMERA val) or
``gts/real_test/results_real_test_scene_1_0000.pkl`` (REAL test). Fields: ``gt_RTs``,
``gt_class_ids``, ``gt_scales``, ``gt_handle_visibility`` (all 1 when missing), plus
``image_path`` and ``gt_bboxes`` when known. Files we write also hold ``gt_instance_ids`` (the
mask id of each object), which the public code ignores and our reader uses to match instances.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry import ObjectPose
from .atomic import atomic_write_bytes
from .pickle_fields import PickleFields, exact_last_row
from .portable_pickle import portable_pickle_bytes
from .safe_pickle import safe_load_pickle


@dataclass(frozen=True)
class FrameGroundTruth:
    """The GT objects of one frame (G of them), as stored in a GT pickle.

    Attributes:
        class_ids: (G,) int class ids.
        rts: (G, 4, 4) float64 poses [[s R, t], [0, 0, 0, 1]].
        scales: (G, 3) float64 NOCS box extents (norm 1 by convention).
        handle_visibility: (G,) int, 1 = mug handle visible (1 for other classes).
        bboxes: (G, 4) int y1, x1, y2, x2 (zeros when unknown).
        image_path: the frame's path prefix ("" when unknown).
        instance_ids: (G,) mask instance id per object, or None when the file does not say.
        source: the file this came from ("" if built in memory).
    """

    class_ids: np.ndarray
    rts: np.ndarray
    scales: np.ndarray
    handle_visibility: np.ndarray
    bboxes: np.ndarray
    image_path: str = ""
    instance_ids: np.ndarray | None = None
    source: str = ""

    def __len__(self) -> int:
        return len(self.class_ids)

    def pose(self, index: int) -> ObjectPose | None:
        """Object ``index`` as an ``ObjectPose`` (None when its RT is not a positive similarity)."""
        try:
            return ObjectPose.from_rt(
                int(self.class_ids[index]), self.rts[index], self.scales[index],
                handle_visible=bool(self.handle_visibility[index]),
            )
        except ValueError:
            return None


def gt_split_name(*, real: bool, split: str) -> str:
    """The GT folder / name prefix of a data split: CAMERA ``val`` -> ``val``, REAL ``test`` -> ``real_test``."""
    return f"real_{split}" if real else split


def gt_pickle_name(gt_split: str, folder: str, frame: str) -> str:
    """The public GT file name, e.g. ``results_val_00000_0000.pkl``."""
    return f"results_{gt_split}_{folder}_{frame}.pkl"


def find_gt_pickle(gts_dir: str | os.PathLike, gt_split: str, folder: str, frame: str) -> Path | None:
    """The GT pickle of a frame under ``gts_dir`` (the ``gts`` root or its split folder), or None."""
    name = gt_pickle_name(gt_split, folder, frame)
    for candidate in (Path(gts_dir) / gt_split / name, Path(gts_dir) / name):
        if candidate.is_file():
            return candidate
    return None


def gt_from_dict(data: object, *, source: str | os.PathLike = "") -> FrameGroundTruth:
    """Validate an unpickled GT dict (see ``read_gt_pickle``)."""
    fields = PickleFields(source, data)
    class_ids = fields.class_ids("gt_class_ids")
    count = len(class_ids)
    instance_ids = fields.int_vector("gt_instance_ids", count) if fields.has("gt_instance_ids") else None
    return FrameGroundTruth(
        class_ids=class_ids,
        rts=fields.poses("gt_RTs", count),
        scales=fields.scales("gt_scales", count),
        handle_visibility=fields.int_vector("gt_handle_visibility", count, default=1),
        bboxes=fields.boxes("gt_bboxes", count, required=False),
        image_path=fields.text("image_path", ""),
        instance_ids=instance_ids,
        source=os.fspath(source),
    )


def read_gt_pickle(path: str | os.PathLike) -> FrameGroundTruth:
    """Load and validate a GT pickle with the restricted unpickler.

    Raises:
        DataError: unreadable or unsafe pickle, a missing ``gt_RTs`` / ``gt_class_ids`` /
            ``gt_scales``, or an invalid field (named in the message).
    """
    return gt_from_dict(safe_load_pickle(path), source=path)


def gt_to_dict(gt: FrameGroundTruth) -> dict:
    """The plain dict of a GT pickle (int32 ids, float64 poses with an exact last row).

    Raises:
        ValueError: inconsistent counts or invalid values.
    """
    data = {
        "image_path": str(gt.image_path),
        "gt_class_ids": np.asarray(gt.class_ids).reshape(-1).astype(np.int32),
        "gt_RTs": exact_last_row(gt.rts, name="gt_RTs"),
        "gt_scales": np.asarray(gt.scales, dtype=np.float64).reshape(-1, 3),
        "gt_handle_visibility": np.asarray(gt.handle_visibility).reshape(-1).astype(np.int32),
        "gt_bboxes": np.asarray(gt.bboxes).reshape(-1, 4).astype(np.int32),
    }
    if gt.instance_ids is not None:
        data["gt_instance_ids"] = np.asarray(gt.instance_ids).reshape(-1).astype(np.int32)
    try:  # the reader's checks, so that we never write a file we would refuse to read
        gt_from_dict(data, source=gt.source or "<ground truth>")
    except DataError as exc:
        raise ValueError(f"invalid ground truth: {exc}") from None
    return data


def write_gt_pickle(path: str | os.PathLike, gt: FrameGroundTruth) -> None:
    """Write a GT pickle atomically (loadable by numpy 1.x and 2.x and the public code)."""
    atomic_write_bytes(path, portable_pickle_bytes(gt_to_dict(gt)))
