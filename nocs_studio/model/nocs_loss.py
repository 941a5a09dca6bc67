"""The NOCS loss: per-pixel bin cross-entropy or soft-L1, on mask pixels, symmetry-aware.

For each positive RoI the loss is the mean over its valid (mask) pixels and the three axes, taken on
the GT class's outputs only. For classes symmetric about the NOCS y axis (bottle, bowl, can) any
yaw of the object is the same object, so the target is ambiguous: the loss is the minimum over the
target rotated about y by 0, 60, ..., 300 degrees (a rotation of ``NOCS - 0.5``), as in the paper.
The RoI losses are averaged over the RoIs that have at least one valid pixel.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from ..geometry import rotation_about_y
from .nocs_coding import nocs_to_bins

SOFT_L1_KNEE = 0.1
"""|d| where the soft-L1 loss turns from quadratic (5 d^2) to linear (|d| - 0.05)."""


def soft_l1(diff: torch.Tensor) -> torch.Tensor:
    """The paper's soft-L1: ``5 d^2`` for ``|d| <= 0.1``, else ``|d| - 0.05`` (continuous, C1)."""
    a = diff.abs()
    return torch.where(a <= SOFT_L1_KNEE, 5.0 * diff * diff, a - 0.5 * SOFT_L1_KNEE)


def symmetry_rotations(steps: int, *, dtype=torch.float32, device=None) -> torch.Tensor:
    """(steps, 3, 3) rotations about y by ``2 pi k / steps``, k = 0..steps-1 (the first is I)."""
    angles = 2.0 * math.pi * np.arange(steps) / steps
    return torch.as_tensor(rotation_about_y(angles), dtype=dtype, device=device)


def rotate_nocs_about_y(nocs: torch.Tensor, rotations: torch.Tensor) -> torch.Tensor:
    """(N, R, 3, M, M): ``R_r (nocs - 0.5) + 0.5`` for (N, 3, M, M) maps and (R, 3, 3) rotations."""
    return torch.einsum("rij,njxy->nrixy", rotations.to(nocs), nocs - 0.5) + 0.5


def nocs_loss(
    head_output: torch.Tensor,
    targets: torch.Tensor,
    valid: torch.Tensor,
    labels: torch.Tensor,
    *,
    mode: str = "bins",
    symmetric_class_ids: tuple[int, ...] = (),
    symmetry_steps: int = 6,
) -> torch.Tensor:
    """Scalar NOCS loss over a batch of positive RoIs.

    Args:
        head_output: (N, 3, K, M, M) the GT class's outputs: bin logits (K = B) or values (K = 1).
        targets: (N, 3, M, M) GT NOCS values (see ``crop_nocs_targets``).
        valid: (N, M, M) bool, the pixels that carry a target (the object's mask).
        labels: (N,) the GT class of each RoI (decides symmetry).
        mode: ``bins`` (cross-entropy over the bins of each axis) or ``regression`` (soft-L1).
        symmetric_class_ids: classes whose loss is the minimum over the rotated targets.
        symmetry_steps: rotations about y tried for them (6: every 60 degrees).

    Returns:
        The mean per-RoI loss; ``0 * head_output.sum()`` (keeps the graph) when no RoI has a
        valid pixel.
    """
    num_rois = head_output.shape[0]
    counts = valid.flatten(1).sum(dim=1) if num_rois else valid.new_zeros((0,), dtype=torch.int64)
    keep = counts > 0
    if not bool(keep.any()):
        return head_output.sum() * 0.0
    head_output, targets, valid, labels, counts = (
        head_output[keep], targets[keep], valid[keep], labels[keep], counts[keep]
    )
    symmetric = torch.isin(labels, torch.as_tensor(symmetric_class_ids, dtype=labels.dtype, device=labels.device))
    steps = symmetry_steps if bool(symmetric.any()) else 1
    rotated = rotate_nocs_about_y(targets, symmetry_rotations(steps, dtype=targets.dtype, device=targets.device))  # (N, R, 3, M, M)

    if mode == "bins":
        num_bins = head_output.shape[2]
        log_probs = F.log_softmax(head_output, dim=2)  # (N, 3, B, M, M)
        bins = nocs_to_bins(rotated, num_bins)  # (N, R, 3, M, M)
        expanded = log_probs[:, None].expand(-1, steps, -1, -1, -1, -1)
        per_pixel = -expanded.gather(3, bins[:, :, :, None]).squeeze(3)
    elif mode == "regression":
        per_pixel = soft_l1(head_output[:, None, :, 0] - rotated)
    else:
        raise ValueError(f"unknown NOCS mode {mode!r}")

    weights = valid[:, None, None].to(per_pixel.dtype)
    per_rotation = (per_pixel * weights).sum(dim=(2, 3, 4)) / (3.0 * counts.to(per_pixel.dtype))[:, None]
    per_roi = torch.where(symmetric, per_rotation.min(dim=1).values, per_rotation[:, 0])
    return per_roi.mean()
