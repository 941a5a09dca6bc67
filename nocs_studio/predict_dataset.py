"""``nocs-studio predict``: run a method over a NOCS dataset and write per-image results pickles.

Methods:

- ``nocs``: the NOCS R-CNN and the similarity fitter (``nocs_studio.pipeline.Predictor``);
- ``icp-baseline``: the network's masks, poses by ICP to a random model of the category
  (``nocs_studio.baselines.icp``);
- ``oracle``: the GT masks and GT NOCS maps through the fitter: the fitter's ceiling, no network;
- ``icp-baseline`` with ``gt_masks``: the ICP baseline on the GT masks (its ceiling, no network).

Each frame gives ``OUT/results_<gt split>_<folder>_<frame>.pkl`` (the public naming) with the
frame's ground truth from its GT pickle (the dataset's ``gts`` folder, found next to the data) so
that ``nocs-studio eval OUT`` scores the run, and ``image_path`` = the frame's path prefix so that
the viewer can match results to frames. Detections whose pose could not be fitted are left out
(a results pickle needs a pose per prediction); the summary counts them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .detection import Detection
from .errors import DataError, NocsError
from .frames import Frame
from .geometry import Intrinsics
from .io.gt_pickles import FrameGroundTruth, gt_pickle_name
from .io.results import ImageResult, write_result

METHODS = ("nocs", "icp-baseline", "oracle")


@dataclass(frozen=True)
class PredictSummary:
    """What a run wrote: frames, detections kept, detections dropped for a failed fit."""

    frames: int
    detections: int
    failed_fits: int
    out_dir: Path


def _mask_box_yxyx(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return np.zeros(4, np.int32)
    return np.array([rows.min(), cols.min(), rows.max() + 1, cols.max() + 1], np.int32)


def frame_ground_truth(dataset, index: int, frame: Frame) -> FrameGroundTruth:
    """The frame's GT pickle, else the GT poses attached to its labels, else no objects."""
    gt = dataset.ground_truth(index)
    if gt is not None:
        return gt
    posed = [inst for inst in (frame.gt.objects() if frame.gt else ()) if inst.pose is not None]
    return FrameGroundTruth(
        class_ids=np.array([inst.class_id for inst in posed], np.int64),
        rts=np.array([inst.pose.rt for inst in posed], np.float64).reshape(-1, 4, 4),
        scales=np.array([inst.pose.extents for inst in posed], np.float64).reshape(-1, 3),
        handle_visibility=np.array([int(inst.pose.handle_visible) for inst in posed], np.int64),
        bboxes=np.array([_mask_box_yxyx(inst.mask) for inst in posed], np.int32).reshape(-1, 4),
    )


def oracle_detections(frame: Frame, *, seed: int = 0, source: str | os.PathLike = "") -> list[Detection]:
    """GT masks and GT NOCS maps through the fitter (score 1): what a perfect network would give.

    Raises:
        DataError: the frame has no instance labels or no NOCS map.
    """
    from .pipeline import fit_nocs_pose

    if frame.gt is None:
        raise DataError(source or frame.frame_id, "the oracle needs GT masks: this frame has no meta/mask files")
    rng = np.random.default_rng(seed)
    detections = []
    for inst in frame.gt.objects():
        if inst.nocs is None:
            raise DataError(source or frame.frame_id, "the oracle needs GT NOCS maps: this frame has no coord file")
        if not inst.mask.any():
            continue
        handle_visible = inst.pose.handle_visible if inst.pose is not None else True
        pose, report = fit_nocs_pose(inst.class_id, inst.mask, inst.nocs, frame.depth_m, frame.intrinsics,
                                     rng=rng, handle_visible=handle_visible)
        y1, x1, y2, x2 = _mask_box_yxyx(inst.mask)
        detections.append(Detection(
            class_id=inst.class_id, score=1.0, box_xyxy=np.array([x1, y1, x2, y2], np.float32),
            mask=inst.mask, nocs_map=np.where(inst.mask[..., None], inst.nocs, 0).astype(np.float32),
            pose=pose, fit=report,
        ))
    return detections


def detections_to_result(
    detections: list[Detection], gt: FrameGroundTruth, *, image_id: int | str, image_path: str
) -> ImageResult:
    """An ``ImageResult`` of the detections with a pose (failed fits are left out) and the GT."""
    posed = [d for d in detections if d.pose is not None]
    return ImageResult(
        source="",
        image_id=image_id,
        image_path=image_path,
        gt_class_ids=np.asarray(gt.class_ids),
        gt_rts=np.asarray(gt.rts).reshape(-1, 4, 4),
        gt_scales=np.asarray(gt.scales).reshape(-1, 3),
        gt_handle_visibility=np.asarray(gt.handle_visibility),
        gt_bboxes=np.asarray(gt.bboxes).reshape(-1, 4),
        pred_class_ids=np.array([d.class_id for d in posed], np.int64),
        pred_bboxes=np.array([d.box_yxyx for d in posed], np.int32).reshape(-1, 4),
        pred_scores=np.array([d.score for d in posed], np.float64),
        pred_rts=np.array([d.pose.rt for d in posed], np.float64).reshape(-1, 4, 4),
        pred_scales=np.array([d.pose.extents for d in posed], np.float64).reshape(-1, 3),
    )


def predict_dataset(
    data: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    method: str = "nocs",
    checkpoint: str | os.PathLike | None = None,
    gts_dir: str | os.PathLike | None = None,
    intrinsics: Intrinsics | None = None,
    limit: int | None = None,
    device: str = "auto",
    batch_size: int = 1,
    gt_masks: bool = False,
    seed: int = 0,
    progress: bool = True,
) -> PredictSummary:
    """Run ``method`` over the frames of ``data`` and write one results pickle per frame.

    Args:
        data: anything ``open_nocs_dataset`` opens (dataset root, split, frame folder).
        out_dir: folder for the ``results_*.pkl`` files (created).
        method: one of ``METHODS``.
        checkpoint: the model file (``nocs`` and ``icp-baseline``).
        gts_dir: GT pickles; default: the ``gts`` folder next to the data, if any.
        intrinsics: the camera, instead of the CAMERA / REAL275 presets.
        limit: only the first ``limit`` frames.
        device: torch device for the network (``auto``: CUDA when available).
        batch_size: frames per network call (``nocs``; larger batches pay off on a GPU).
        gt_masks: ``icp-baseline`` on the GT masks instead of the network's (no checkpoint needed).
        seed: RANSAC / ICP seed (each frame starts from it).
        progress: show a tqdm progress bar.

    Raises:
        NocsError: a bad argument; DataError: unreadable data or checkpoint.
    """
    from .io.dataset import find_gts_dir, open_nocs_dataset

    if method not in METHODS:
        raise NocsError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    if limit is not None and limit < 1:
        raise NocsError(f"--limit must be at least 1, got {limit}")
    if gt_masks and method != "icp-baseline":
        raise NocsError("--gt-masks applies to --method icp-baseline only (the oracle always uses GT masks)")
    if method != "oracle" and not gt_masks and checkpoint is None:
        raise NocsError(f"--method {method} needs a model checkpoint (--model CKPT)")
    data = Path(data)
    if gts_dir is None:
        gts_dir = find_gts_dir(data)
    dataset = open_nocs_dataset(data, gts_dir=gts_dir, intrinsics=intrinsics)
    if batch_size < 1:
        raise NocsError(f"--batch-size must be at least 1, got {batch_size}")
    run = _frame_method(method, checkpoint, device=device, seed=seed, batch_size=batch_size, gt_masks=gt_masks)  # a bad checkpoint fails before any write
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DataError(out, "exists and is not a folder")
    count = len(dataset) if limit is None else min(limit, len(dataset))
    from tqdm import tqdm

    kept = failed = 0
    with tqdm(total=count, desc=f"predict ({method})", unit="frame", disable=not progress) as bar:
        for start in range(0, count, batch_size):
            indices = range(start, min(start + batch_size, count))
            frames = [dataset.load_frame(i) for i in indices]
            sources = [dataset.records[i].files.color for i in indices]
            for index, frame, detections in zip(indices, frames, run(frames, sources)):
                record = dataset.records[index]
                n_posed = sum(d.pose is not None for d in detections)
                kept, failed = kept + n_posed, failed + len(detections) - n_posed
                result = detections_to_result(
                    detections, frame_ground_truth(dataset, index, frame),
                    image_id=index, image_path=(record.files.folder / record.files.prefix).as_posix(),
                )
                write_result(out / gt_pickle_name(record.gt_split, record.folder_name, record.files.prefix), result)
            bar.update(len(frames))
    return PredictSummary(frames=count, detections=kept, failed_fits=failed, out_dir=out)


def gt_mask_icp_detections(frame: Frame, *, seed: int = 0, source: str | os.PathLike = "") -> list[Detection]:
    """The ICP baseline on the GT masks (score 1): its ceiling, as ``oracle`` is the fitter's."""
    from .baselines.icp import icp_pose

    rng = np.random.default_rng(seed)
    detections = []
    for detection in oracle_detections(frame, seed=seed, source=source):
        pose, report = icp_pose(detection.class_id, detection.mask, frame.depth_m, frame.intrinsics, rng=rng)
        detections.append(Detection(detection.class_id, 1.0, detection.box_xyxy, detection.mask,
                                    detection.nocs_map, pose, report))
    return detections


def _frame_method(method: str, checkpoint, *, device: str, seed: int, batch_size: int, gt_masks: bool = False):
    """A function (frames, their colour files) -> detections per frame, for ``method``."""
    if method == "oracle":
        return lambda frames, sources: [oracle_detections(f, seed=seed, source=s) for f, s in zip(frames, sources)]
    if method == "icp-baseline" and gt_masks:
        return lambda frames, sources: [gt_mask_icp_detections(f, seed=seed, source=s) for f, s in zip(frames, sources)]
    from .pipeline import Predictor

    predictor = Predictor.load(checkpoint, device=device, seed=seed, batch_size=batch_size)
    if method == "icp-baseline":
        from .baselines.icp import IcpBaseline

        baseline = IcpBaseline(predictor, seed=seed)
        return lambda frames, sources: [baseline.predict(f.rgb, f.depth_m, f.intrinsics) for f in frames]
    return lambda frames, sources: predictor.predict_batch(
        [f.rgb for f in frames], [f.depth_m for f in frames], [f.intrinsics for f in frames]
    )
