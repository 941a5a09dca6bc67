"""VOC all-point average precision for a whole threshold grid at once."""

from __future__ import annotations

import numpy as np


def average_precision(true_positive: np.ndarray, scores: np.ndarray, num_gt: int) -> np.ndarray:
    """AP (fraction in [0, 1]) of ranked detections, for every threshold row at once.

    Detections are ranked by ``np.argsort(scores)[::-1]`` (so tied scores rank as in the public
    code). Precision = cumulative TP / rank (float64); recall = cumulative TP / ``num_gt`` computed
    in float32, as the public code does; precision is padded with 0 at both ends and recall with 0
    and 1; after the right-to-left maximum envelope, AP sums precision over the recall steps.

    Args:
        true_positive: (..., N) bool, whether detection n is matched at each threshold.
        scores: (N,) detection scores, shared by all thresholds.
        num_gt: number of ground-truth objects (> 0).

    Returns:
        (...) float64 AP per threshold.
    """
    true_positive = np.asarray(true_positive, dtype=bool)
    if num_gt <= 0:
        raise ValueError("average precision needs at least one ground truth")
    lead = true_positive.shape[:-1]
    n = true_positive.shape[-1]
    flat = true_positive.reshape(int(np.prod(lead)), n)
    order = np.argsort(np.asarray(scores, dtype=np.float64))[::-1]
    hits = np.cumsum(flat[:, order], axis=1)
    precision = hits / (np.arange(n) + 1)
    recall = hits.astype(np.float32) / int(num_gt)   # a Python int keeps the division in float32
    rows = len(flat)
    precision = np.concatenate([np.zeros((rows, 1)), precision, np.zeros((rows, 1))], axis=1)
    recall = np.concatenate([np.zeros((rows, 1)), recall.astype(np.float64), np.ones((rows, 1))], axis=1)
    envelope = np.maximum.accumulate(precision[:, ::-1], axis=1)[:, ::-1]
    # Steps where recall does not change add exactly 0, so summing over all steps is the VOC sum.
    ap = np.sum(np.diff(recall, axis=1) * envelope[:, 1:], axis=1)
    return ap.reshape(lead)
