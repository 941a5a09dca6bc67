"""GT NOCS targets cropped to RoIs like Mask R-CNN's mask targets, without bleeding background in.

A plain RoIAlign of the NOCS map would average object pixels with the zeros around the object
(and with a neighbouring object's values) wherever a sample's bilinear footprint crosses the mask
border, giving targets that pull towards 0 exactly where the fitter needs accurate points. Instead,
per instance, ``nocs * mask`` and ``mask`` are cropped with the same RoIAlign and divided
(normalised convolution): each target is a weighted mean of that object's own pixels only. The
target is valid where the cropped mask exceeds 0.5, which is exactly where torchvision's mask
target (the same RoIAlign of the same mask) is foreground.
"""

from __future__ import annotations

import torch
from torchvision.ops import roi_align


def crop_nocs_targets(
    nocs: torch.Tensor,
    masks: torch.Tensor,
    boxes: torch.Tensor,
    matched_idxs: torch.Tensor,
    size: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """NOCS targets and their validity on a ``size`` x ``size`` grid over each RoI.

    Args:
        nocs: (3, H, W) the image's NOCS map (values in [0, 1] inside the instance masks).
        masks: (G, H, W) instance masks (any dtype; non-zero = inside).
        boxes: (N, 4) RoIs (x1, y1, x2, y2) in the same pixel coordinates.
        matched_idxs: (N,) the GT instance of each RoI.
        size: output grid size M (28 for the NOCS head).

    Returns:
        ``(targets (N, 3, M, M), valid (N, M, M) bool)``; targets are 0 where not valid.
    """
    num_rois = boxes.shape[0]
    dtype = nocs.dtype if nocs.is_floating_point() else torch.float32
    if num_rois == 0:
        return (nocs.new_zeros((0, 3, size, size), dtype=dtype),
                torch.zeros((0, size, size), dtype=torch.bool, device=nocs.device))
    # Only the matched instances are cropped: a frame has up to ~20, a RoI batch uses a few.
    used, inverse = torch.unique(matched_idxs, return_inverse=True)
    instance_masks = (masks[used] != 0).to(dtype)[:, None]
    stacked = torch.cat([nocs.to(dtype)[None] * instance_masks, instance_masks], dim=1)
    rois = torch.cat([inverse[:, None].to(dtype), boxes.to(dtype)], dim=1)
    # Same call as torchvision's mask targets (spatial scale 1, adaptive sampling, aligned=False),
    # so the NOCS grid lines up with the mask grid pixel for pixel.
    cropped = roi_align(stacked, rois, (size, size), 1.0)
    coverage = cropped[:, 3]
    valid = coverage > 0.5
    targets = cropped[:, :3] / coverage.clamp_min(1e-6)[:, None]
    targets = torch.where(valid[:, None], targets, torch.zeros((), dtype=dtype, device=targets.device))
    return targets, valid
