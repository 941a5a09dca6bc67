"""Consistency of generated data: poses re-fitted from the written files against the stored GT.

A re-fit from ``_coord.png`` + ``_depth.png`` inside ``_mask.png`` that agrees with the GT pickle
proves that the NOCS maps, masks, depth, intrinsics and poses of a dataset agree; everything is
read through the project's reader, so it also proves the files load.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry import FitError, backproject, fit_similarity, rotation_angle_deg
from ..io.dataset import find_gts_dir, open_nocs_dataset
from ..io.nocs_files import read_coord, read_depth, read_mask


MEDIAN_LIMITS = {"rotation_deg": 1.0, "translation_mm": 5.0}
"""Median errors under which a dataset's files agree with its GT (``nocs-studio check``)."""


@dataclass(frozen=True)
class ConsistencyReport:
    """Per-object errors of the re-fitted poses (objects with at least ``min_pixels`` depth pixels).

    Attributes:
        rotation_deg: (N,) geodesic rotation error (full rotation, symmetric classes too); the
            errors of an object whose files give no fit (``FitError``) are infinite.
        translation_m: (N,) translation error.
        scale_rel: (N,) relative scale error.
        frames: frames checked.
    """

    rotation_deg: np.ndarray
    translation_m: np.ndarray
    scale_rel: np.ndarray
    frames: int

    def summary(self) -> dict:
        """Medians and 90th percentiles, and whether the medians are within ``MEDIAN_LIMITS``; JSON-ready."""
        def stats(values: np.ndarray) -> dict:
            def number(value: float) -> float | None:  # None (JSON null) for a failed fit's infinity
                return float(value) if np.isfinite(value) else None

            if not len(values):
                return {}
            with np.errstate(invalid="ignore"):  # interpolating between infinities
                return {"median": number(np.median(values)), "p90": number(np.percentile(values, 90))}

        summary = {
            "frames": self.frames,
            "objects": int(len(self.rotation_deg)),
            "unfitted_objects": int(np.isinf(self.rotation_deg).sum()),
            "rotation_deg": stats(self.rotation_deg),
            "translation_mm": stats(1000.0 * self.translation_m),
            "scale_percent": stats(100.0 * np.abs(self.scale_rel)),
            "median_limits": MEDIAN_LIMITS,
        }
        medians = [summary[key].get("median") for key in MEDIAN_LIMITS]
        summary["agrees"] = all(m is not None and m <= limit for m, limit in zip(medians, MEDIAN_LIMITS.values()))
        return summary


def check_consistency(split_dir: str | Path, gts_dir: str | Path | None = None, *, min_pixels: int = 50,
                      seed: int = 0, progress: bool = False) -> ConsistencyReport:
    """Re-fit every GT object of a dataset from its files and compare with its GT pose.

    Args:
        split_dir: the data (dataset root, split or frame folder).
        gts_dir: its GT pickles (default: the ``gts`` folder next to the data).

    Raises:
        DataError: the data or GT folder does not open, there is no GT folder, or no frame has a
            GT pose to compare.
    """
    from tqdm import tqdm

    gts_dir = gts_dir if gts_dir is not None else find_gts_dir(split_dir)
    if gts_dir is None:
        raise DataError(split_dir, "no gts folder next to the data (give the GT folder)")
    dataset = open_nocs_dataset(split_dir, gts_dir=gts_dir)
    rotation, translation, scale = [], [], []
    for index in tqdm(range(len(dataset)), unit="frame", desc="check", disable=not progress):
        frame = dataset[index]
        files = dataset.files(index)
        ids = read_mask(files.mask)
        nocs = read_coord(files.coord)
        depth = read_depth(files.depth)
        for inst in frame.gt.objects():
            if inst.pose is None:
                continue
            points, (rows, cols) = backproject(depth, frame.intrinsics, ids == inst.instance_id)
            if len(points) < min_pixels:
                continue
            try:
                fit = fit_similarity(nocs[rows, cols], points, rng=seed)
            except FitError:  # no pose from the files at all: an error beyond any limit
                errors = (np.inf, np.inf, np.inf)
            else:
                gt = inst.pose
                # the full rotation even for symmetric classes: generated NOCS maps are exact, so
                # they fix the yaw too (a stricter check than the evaluation's)
                errors = (float(rotation_angle_deg(fit.rotation, gt.rotation)),
                          float(np.linalg.norm(fit.translation - gt.translation)), fit.scale / gt.scale - 1.0)
            for values, error in zip((rotation, translation, scale), errors):
                values.append(error)
    if not rotation:
        raise DataError(gts_dir, f"no GT pose of an object with {min_pixels}+ depth pixels in {len(dataset)} frames of {split_dir}")
    return ConsistencyReport(np.array(rotation), np.array(translation), np.array(scale), len(dataset))
