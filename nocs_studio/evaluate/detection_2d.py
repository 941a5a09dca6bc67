"""2D detection scores from the boxes of results pickles: AP at box IoU 0.5, recall, false positives.

Real frames are often labelled with 2D boxes only (or exported by the annotation tool, whose GT
pickles carry boxes), and a detector that misses objects or fires on background is judged on the
image before any pose: these are the figures that say so.

Per class and image, predictions in descending score order each take the unmatched ground truth
of the same class with the highest box IoU, when that IoU is at least 0.5 (COCO's and
torchmetrics' ``>=``). AP is the VOC all-point AP of ``ap.average_precision`` (the one the 3D
metrics use). At the operating point (score >= ``score_threshold``, 0.5 by default):

- recall: matched ground truths over all ground truths of the class;
- false positives per image: predictions of the class above the threshold that match no ground
  truth, over all scored images (images with no ground truth count: negative frames are where
  background firings show).

An image is scored only when its ground truth has boxes (``gt_bboxes``; a results pickle without
them stores zeros): an image whose every GT box is all-zero while it has GT objects is skipped and
counted in ``images_without_boxes``. Boxes are (y1, x1, y2, x2) pixels, the results' layout;
areas are ``(y2 - y1) * (x2 - x1)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..categories import CLASS_NAMES, OBJECT_CLASS_IDS
from ..io.results import ImageResult
from .ap import average_precision

BOX_IOU_THRESHOLD = 0.5
SCORE_THRESHOLD = 0.5


def box_iou_2d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(A, B) IoU of boxes (y1, x1, y2, x2); 0 where either box has no area."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    top = np.maximum(a[:, None, 0], b[None, :, 0])
    left = np.maximum(a[:, None, 1], b[None, :, 1])
    bottom = np.minimum(a[:, None, 2], b[None, :, 2])
    right = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(bottom - top, 0, None) * np.clip(right - left, 0, None)
    area_a = np.clip(a[:, 2] - a[:, 0], 0, None) * np.clip(a[:, 3] - a[:, 1], 0, None)
    area_b = np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def match_boxes(iou: np.ndarray, threshold: float = BOX_IOU_THRESHOLD) -> np.ndarray:
    """For predictions in rank order, the GT index each one takes (-1: none); greedy, one to one."""
    taken = np.zeros(iou.shape[1], dtype=bool)
    match = np.full(iou.shape[0], -1, dtype=np.int64)
    for p in range(iou.shape[0]):
        candidates = np.where(taken, -1.0, iou[p])
        if candidates.size and candidates.max() >= threshold:
            g = int(np.argmax(candidates))
            match[p] = g
            taken[g] = True
    return match


@dataclass(frozen=True)
class Detection2DReport:
    """2D detection figures per class (``OBJECT_CLASS_IDS`` order) and overall.

    Attributes:
        ap50: (6,) AP in percent at box IoU 0.5 (NaN for a class without ground truth).
        recall: (6,) recall at score >= ``score_threshold`` (NaN without ground truth).
        false_positives: (6,) unmatched predictions at score >= ``score_threshold``.
        num_gt: (6,) ground truths; num_pred: (6,) predictions (all scores).
        num_images: images scored; images_without_boxes: images skipped for lack of GT boxes.
        score_threshold: the operating point of ``recall`` and ``false_positives``.
    """

    ap50: np.ndarray
    recall: np.ndarray
    false_positives: np.ndarray
    num_gt: np.ndarray
    num_pred: np.ndarray
    num_images: int
    images_without_boxes: int
    score_threshold: float

    @property
    def mean_ap50(self) -> float | None:
        present = self.num_gt > 0
        return float(np.mean(self.ap50[present])) if present.any() else None

    @property
    def overall_recall(self) -> float | None:
        total = int(self.num_gt.sum())
        if total == 0:
            return None
        return float(np.nansum(self.recall * self.num_gt) / total)

    @property
    def false_positives_per_image(self) -> float | None:
        return float(self.false_positives.sum() / self.num_images) if self.num_images else None

    def to_dict(self) -> dict:
        """JSON-ready numbers (percent for AP and recall), per class and overall."""
        def value(x: float) -> float | None:
            return None if np.isnan(x) else round(float(x), 4)

        per_class = {}
        for i, class_id in enumerate(OBJECT_CLASS_IDS):
            per_class[CLASS_NAMES[class_id]] = {
                "num_gt": int(self.num_gt[i]), "num_pred": int(self.num_pred[i]),
                "ap50": value(self.ap50[i]), "recall": value(100.0 * self.recall[i]),
                "false_positives": int(self.false_positives[i]),
            }
        recall = self.overall_recall
        return {
            "box_iou_threshold": BOX_IOU_THRESHOLD,
            "score_threshold": self.score_threshold,
            "num_images": self.num_images,
            "images_without_boxes": self.images_without_boxes,
            "mean_ap50": None if self.mean_ap50 is None else round(self.mean_ap50, 4),
            "recall": None if recall is None else round(100.0 * recall, 4),
            "false_positives_per_image": (None if self.false_positives_per_image is None
                                          else round(self.false_positives_per_image, 4)),
            "per_class": per_class,
        }

    def format_table(self) -> str:
        """Classes as rows: #gt, #pred, AP50, recall and false positives at the threshold; then the mean."""
        t = self.score_threshold
        lines = [f"2D detection: {self.num_images} images, box IoU >= {BOX_IOU_THRESHOLD}, "
                 f"recall and false positives at score >= {t:g}",
                 f"{'class':<8}{'#gt':>6}{'#pred':>7}{'AP50':>8}{'recall':>8}{'FP':>6}"]
        for i, class_id in enumerate(OBJECT_CLASS_IDS):
            ap = "-" if np.isnan(self.ap50[i]) else f"{self.ap50[i]:.1f}"
            rec = "-" if np.isnan(self.recall[i]) else f"{100 * self.recall[i]:.1f}"
            lines.append(f"{CLASS_NAMES[class_id]:<8}{int(self.num_gt[i]):>6}{int(self.num_pred[i]):>7}"
                         f"{ap:>8}{rec:>8}{int(self.false_positives[i]):>6}")
        mean = "-" if self.mean_ap50 is None else f"{self.mean_ap50:.1f}"
        rec = "-" if self.overall_recall is None else f"{100 * self.overall_recall:.1f}"
        lines.append(f"{'mean':<8}{int(self.num_gt.sum()):>6}{int(self.num_pred.sum()):>7}{mean:>8}{rec:>8}"
                     f"{int(self.false_positives.sum()):>6}")
        fppi = self.false_positives_per_image
        lines.append(f"false positives per image at score >= {t:g}: {'-' if fppi is None else f'{fppi:.2f}'}"
                     + (f"; {self.images_without_boxes} images without GT boxes skipped"
                        if self.images_without_boxes else ""))
        return "\n".join(lines)


def has_gt_boxes(result: ImageResult) -> bool:
    """Whether the image's ground truth can be scored in 2D (no objects, or a box for each)."""
    boxes = np.asarray(result.gt_bboxes).reshape(-1, 4)
    return len(boxes) == 0 or bool(np.all(np.any(boxes != 0, axis=1)))


def evaluate_2d(results: Sequence[ImageResult], *, score_threshold: float = SCORE_THRESHOLD) -> Detection2DReport:
    """Score the 2D boxes of ``results`` (see the module docstring)."""
    n = len(OBJECT_CLASS_IDS)
    hits: list[list[np.ndarray]] = [[] for _ in range(n)]
    scores: list[list[np.ndarray]] = [[] for _ in range(n)]
    num_gt = np.zeros(n, np.int64)
    num_pred = np.zeros(n, np.int64)
    recalled = np.zeros(n, np.int64)
    false_positives = np.zeros(n, np.int64)
    scored = skipped = 0
    for result in results:
        if not has_gt_boxes(result):
            skipped += 1
            continue
        scored += 1
        gt_ids = np.asarray(result.gt_class_ids).astype(np.int64)
        gt_boxes = np.asarray(result.gt_bboxes).reshape(-1, 4)
        pred_ids = np.asarray(result.pred_class_ids).astype(np.int64)
        pred_scores = np.asarray(result.pred_scores, dtype=np.float64)
        pred_boxes = np.asarray(result.pred_bboxes).reshape(-1, 4)
        for c, class_id in enumerate(OBJECT_CLASS_IDS):
            gt = np.flatnonzero(gt_ids == class_id)
            pred = np.flatnonzero(pred_ids == class_id)
            num_gt[c] += len(gt)
            num_pred[c] += len(pred)
            if len(pred) == 0:
                continue
            ranked = pred[np.argsort(pred_scores[pred])[::-1]]
            match = match_boxes(box_iou_2d(pred_boxes[ranked], gt_boxes[gt]))
            hits[c].append(match >= 0)
            scores[c].append(pred_scores[ranked])
            confident = pred_scores[ranked] >= score_threshold
            recalled[c] += int(np.sum(confident & (match >= 0)))
            false_positives[c] += int(np.sum(confident & (match < 0)))
    ap50 = np.full(n, np.nan)
    recall = np.full(n, np.nan)
    for c in range(n):
        if num_gt[c] == 0:
            continue
        recall[c] = recalled[c] / num_gt[c]
        ap50[c] = 0.0 if not hits[c] else 100.0 * float(
            average_precision(np.concatenate(hits[c]), np.concatenate(scores[c]), int(num_gt[c])))
    return Detection2DReport(ap50=ap50, recall=recall, false_positives=false_positives, num_gt=num_gt,
                             num_pred=num_pred, num_images=scored, images_without_boxes=skipped,
                             score_threshold=float(score_threshold))
