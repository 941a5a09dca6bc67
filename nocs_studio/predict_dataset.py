"""``nocs-studio predict``: run a method over the frames of a dataset or an RGB-D folder.

Methods:

- ``nocs``: the NOCS R-CNN and the similarity fitter (``nocs_studio.pipeline.Predictor``);
- ``icp-baseline``: the network's masks, poses by ICP to a random model of the category
  (``nocs_studio.baselines.icp``);
- ``oracle``: the GT masks and GT NOCS maps through the fitter: the fitter's ceiling, no network;
- ``icp-baseline`` with ``gt_masks``: the ICP baseline on the GT masks (its ceiling, no network).

Every frame gives ``OUT/detections/<frame>.json`` (``io.detections_json``: class, score, 2D box,
mask, pose, size and fit status of every detection, failed fits included). Frames with ground
truth also give ``OUT/results_<gt split>_<folder>_<frame>.pkl`` (the public naming) with that
ground truth, so that ``nocs-studio eval OUT`` scores the run, and ``image_path`` = the frame's
path prefix so that the viewer can match results to frames. Ground truth is a NOCS dataset's GT
pickles (the ``gts`` folder next to the data) or, for an RGB-D folder, the 2D boxes of its
``boxes.json`` (``io.boxes_2d``). Detections whose pose could not be fitted are left out of the
pickles (a results pickle needs a pose per prediction); the summary counts them.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .detection import Detection
from .errors import DataError, NocsError
from .frames import Frame
from .io.gt_pickles import FrameGroundTruth, gt_pickle_name
from .io.results import ImageResult, write_result

METHODS = ("nocs", "icp-baseline", "oracle")


@dataclass(frozen=True)
class PredictSummary:
    """What a run wrote.

    Attributes:
        frames: frames run.
        detections: detections with a pose (in the results pickles).
        failed_fits: detections whose pose fit failed (in the JSON only, with the reason).
        out_dir: the output folder.
        pickles: results pickles written (frames with ground truth: a NOCS dataset's GT, or the
            2D boxes of an RGB-D folder's ``boxes.json``).
        json_dir: the folder of per-frame detection files (None with ``write_json=False``).
    """

    frames: int
    detections: int
    failed_fits: int
    out_dir: Path
    pickles: int = 0
    json_dir: Path | None = None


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
    limit: int | None = None,
    device: str = "auto",
    batch_size: int = 1,
    gt_masks: bool = False,
    seed: int = 0,
    write_json: bool = True,
    overlays: bool = False,
    progress: bool = True,
) -> PredictSummary:
    """Run ``method`` over the frames of ``data``; write per-frame JSON and, where GT exists, results pickles.

    ``OUT/detections/<frame>.json`` (``io.detections_json``) holds every detection of a frame,
    failed fits included; ``OUT/results_*.pkl`` (the public format, with the frame's ground truth)
    are written for frames with ground truth, so that ``nocs-studio eval OUT`` scores the run: every
    frame of a NOCS dataset (GT from its ``gts`` folder, else the poses of its labels), and the
    frames of an RGB-D folder that its ``boxes.json`` labels (``io.boxes_2d``: 2D boxes only, so
    eval scores them in 2D).

    Args:
        data: anything ``io.sources.open_source`` opens (the inputs of ``nocs-studio view``: a NOCS
            dataset root, split, scene or frame folder, or an RGB-D folder).
        out_dir: output folder (created).
        method: one of ``METHODS``.
        checkpoint: the model file (``nocs`` and ``icp-baseline``); default: the shipped checkpoint.
        gts_dir: GT pickles; default: the ``gts`` folder next to the data, if any (NOCS layouts).
        limit: only the first ``limit`` frames.
        device: torch device for the network (``auto``: CUDA when available).
        batch_size: frames per network call (``nocs``; larger batches pay off on a GPU).
        gt_masks: ``icp-baseline`` on the GT masks instead of the network's (no checkpoint needed).
        seed: RANSAC / ICP seed (each frame starts from it).
        write_json: write ``OUT/detections/``.
        overlays: write ``OUT/overlays/<frame>.jpg``: the detections at score >= 0.5 as 2D boxes,
            projected 3D boxes and labels on the colour image, GT 2D boxes in white.
        progress: show a tqdm progress bar.

    Raises:
        NocsError: a bad argument; DataError: unreadable data or checkpoint.
    """
    from .io.sources import NocsDatasetSource, open_source

    if method not in METHODS:
        raise NocsError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    if limit is not None and limit < 1:
        raise NocsError(f"--limit must be at least 1, got {limit}")
    if batch_size < 1:
        raise NocsError(f"--batch-size must be at least 1, got {batch_size}")
    if gt_masks and method != "icp-baseline":
        raise NocsError("--gt-masks applies to --method icp-baseline only (the oracle always uses GT masks)")
    needs_model = method != "oracle" and not gt_masks
    if needs_model and checkpoint is None:
        from .pipeline import SHIPPED_CHECKPOINT, default_checkpoint

        checkpoint = default_checkpoint()
        if checkpoint is None:
            raise NocsError(f"no model checkpoint: the shipped one ({SHIPPED_CHECKPOINT}) is not installed; "
                            "give one with --model CKPT")
    source = open_source(Path(data), gts_dir=gts_dir)
    note = source.skipped_frames_note()
    if note and progress:
        print(note, file=sys.stderr)
    frames = _NocsFrames(source) if isinstance(source, NocsDatasetSource) else _RgbdFrames(source)
    if not needs_model and not frames.has_gt_labels:
        raise DataError(source.root, f"--method {method}{' --gt-masks' if gt_masks else ''} needs GT masks and NOCS "
                        "maps: this is an RGB-D folder without them")
    run = _frame_method(method, checkpoint, device=device, seed=seed, batch_size=batch_size, gt_masks=gt_masks)  # a bad checkpoint fails before any write
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DataError(out, "exists and is not a folder")
    json_dir = out / "detections" if write_json else None
    count = len(source) if limit is None else min(limit, len(source))
    from tqdm import tqdm

    from .io.detections_json import frame_detections_json, write_frame_detections

    kept = failed = pickles = 0
    with tqdm(total=count, desc=f"predict ({method})", unit="frame", disable=not progress) as bar:
        for start in range(0, count, batch_size):
            indices = range(start, min(start + batch_size, count))
            loaded = [source.load(i) for i in indices]
            paths = [frames.color_path(i) for i in indices]
            for index, frame, path, detections in zip(indices, loaded, paths, run(loaded, paths)):
                n_posed = sum(d.pose is not None for d in detections)
                kept, failed = kept + n_posed, failed + len(detections) - n_posed
                name = frames.name(index)
                if json_dir is not None:
                    write_frame_detections(json_dir / f"{name}.json", frame_detections_json(
                        detections, frame_id=source.frame_ids[index], image=os.path.abspath(path), intrinsics=frame.intrinsics,
                        model=checkpoint if needs_model else None, method=method))
                gt = frames.ground_truth(index, frame)
                if overlays:
                    _write_overlay(out / "overlays" / f"{name}.jpg", frame, detections, gt)
                if gt is not None:
                    result = detections_to_result(detections, gt, image_id=index, image_path=frames.image_path(index))
                    if not frames.gt_has_poses:  # 2D boxes only: eval scores these frames in 2D alone
                        result = replace(result, gt_pose_known=np.zeros(len(gt), np.int64))
                    write_result(out / frames.pickle_name(index), result)
                    pickles += 1
            bar.update(len(loaded))
    return PredictSummary(frames=count, detections=kept, failed_fits=failed, out_dir=out, pickles=pickles,
                          json_dir=json_dir)


def _write_overlay(path: Path, frame: Frame, detections, gt) -> None:
    import cv2

    from .io.atomic import atomic_write_bytes
    from .overlays import detections_overlay

    boxes = None
    if gt is not None and len(gt.bboxes) and np.all(np.any(np.asarray(gt.bboxes) != 0, axis=1)):
        boxes = np.asarray(gt.bboxes, np.float64)[:, [1, 0, 3, 2]]  # (y1, x1, y2, x2) -> (x1, y1, x2, y2)
    image = detections_overlay(frame.rgb, detections, frame.intrinsics, gt_boxes_xyxy=boxes)
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])
    atomic_write_bytes(path, data.tobytes())


class _NocsFrames:
    """Names, GT and results naming of a NOCS dataset's frames (every frame has GT with poses)."""

    has_gt_labels = True
    gt_has_poses = True

    def __init__(self, source):
        self.dataset = source.dataset

    def color_path(self, index: int) -> Path:
        return self.dataset.records[index].files.color

    def name(self, index: int) -> str:
        record = self.dataset.records[index]
        return f"{record.folder_name}_{record.files.prefix}"

    def image_path(self, index: int) -> str:
        record = self.dataset.records[index]
        return (record.files.folder / record.files.prefix).as_posix()

    def pickle_name(self, index: int) -> str:
        record = self.dataset.records[index]
        return gt_pickle_name(record.gt_split, record.folder_name, record.files.prefix)

    def ground_truth(self, index: int, frame: Frame) -> FrameGroundTruth:
        return frame_ground_truth(self.dataset, index, frame)


class _RgbdFrames:
    """The same for an RGB-D folder: GT only for the frames its ``boxes.json`` labels (2D boxes)."""

    has_gt_labels = False
    gt_has_poses = False

    def __init__(self, source):
        from .io.boxes_2d import BOXES_NAME, read_boxes_2d

        self.source = source
        labels_file = source.root / BOXES_NAME
        self.labels = read_boxes_2d(labels_file) if labels_file.is_file() else {}
        unknown = sorted(set(self.labels) - set(source.frame_ids))
        if unknown:
            raise DataError(labels_file, f"labels frames that the folder does not have: {', '.join(unknown[:5])}")

    def color_path(self, index: int) -> Path:
        return self.source.color_path(index)

    def name(self, index: int) -> str:
        return self.source.frame_ids[index]

    def image_path(self, index: int) -> str:
        return self.source.color_path(index).with_suffix("").as_posix()

    def pickle_name(self, index: int) -> str:
        return f"results_{self.source.root.name}_{self.source.frame_ids[index]}.pkl"

    def ground_truth(self, index: int, frame: Frame) -> FrameGroundTruth | None:
        """The frame's 2D boxes as GT (placeholder poses: ``gt_has_poses`` is False), or None unlabelled."""
        labelled = self.labels.get(self.source.frame_ids[index])
        if labelled is None:
            return None
        class_ids, boxes_xyxy = labelled
        count = len(class_ids)
        x1, y1, x2, y2 = (boxes_xyxy[:, k] for k in range(4))
        boxes = np.stack([np.floor(y1), np.floor(x1), np.ceil(y2), np.ceil(x2)], axis=1).astype(np.int32)
        return FrameGroundTruth(class_ids=class_ids, rts=np.tile(np.eye(4), (count, 1, 1)), scales=np.ones((count, 3)),
                                handle_visibility=np.ones(count, np.int64), bboxes=boxes.reshape(-1, 4))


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
