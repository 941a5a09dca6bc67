"""Paste RoI grids (masks, NOCS maps) back into the image: the exact inverse of the RoIAlign crop.

Why not torchvision's ``paste_masks_in_image``: it rounds each box to whole pixels, widens it by
one pixel and resizes the grid into that, which does not invert the ``roi_align(aligned=False)``
that made the training targets; a GT mask cropped and pasted back comes out shifted by about half
a pixel (measured: mask IoU 0.92 and a NOCS bias of 0.01 on a 40-pixel object). For NOCS maps that
shift moves coordinates off the depth pixels they belong to. ``paste_in_image`` instead samples each
grid bilinearly at exactly the positions where the crop sampled it: grid cell ``j`` of a RoI
``[x1, x2]`` sits at pixel coordinate ``x1 + (j + 0.5) (x2 - x1) / M`` (pixel centres at integers),
in the resized image the network saw; output pixels are mapped into that image first.

NOCS maps are pasted as ``nocs * w`` and ``w`` (``w`` the RoI's binary mask) and divided, so each
pixel gets a weighted mean of the object's own cells: neither the zero padding around the grid nor
the head's untrained outputs outside the mask (the loss never sees them) bleed into the map.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def _box_regions(boxes: torch.Tensor, size: int, image_shape: tuple[int, int], scale_xy, dtype, device):
    """Per RoI: (index, (row0, row1), (col0, col1), grid_sample grid (1, h, w, 2)) of the pixels it touches."""
    height, width = int(image_shape[0]), int(image_shape[1])
    sx, sy = float(scale_xy[0]), float(scale_xy[1])
    for n, (x1, y1, x2, y2) in enumerate(boxes.tolist()):
        # roi_align(aligned=False) treats RoIs narrower than one pixel as one pixel wide.
        cell_w, cell_h = max(x2 - x1, 1.0) / size, max(y2 - y1, 1.0) / size
        cols = _pixels_touching(x1, cell_w, size, sx, width)
        rows = _pixels_touching(y1, cell_h, size, sy, height)
        if cols is None or rows is None:
            continue
        # Output pixel u -> cropped-image coordinate (u + 0.5) s - 0.5 -> grid_sample's [-1, 1].
        gx = (((torch.arange(*cols, dtype=dtype, device=device) + 0.5) * sx - 0.5 - x1) / cell_w) * (2.0 / size) - 1.0
        gy = (((torch.arange(*rows, dtype=dtype, device=device) + 0.5) * sy - 0.5 - y1) / cell_h) * (2.0 / size) - 1.0
        yield n, rows, cols, torch.stack(torch.meshgrid(gx, gy, indexing="xy"), dim=-1)[None]


def _pixels_touching(start: float, cell: float, size: int, scale: float, limit: int) -> tuple[int, int] | None:
    """[first, last + 1) output pixels whose sample lies within one cell of the grid (else all 0)."""
    low = (start - 0.5 * cell + 0.5) / scale - 0.5
    high = (start + (size + 0.5) * cell + 0.5) / scale - 0.5
    first, last = max(0, math.floor(low)), min(limit, math.ceil(high) + 1)
    return (first, last) if first < last else None


def _sample(grid: torch.Tensor, at: torch.Tensor) -> torch.Tensor:
    return F.grid_sample(grid, at, mode="bilinear", padding_mode="zeros", align_corners=False)[0]


def paste_in_image(
    grids: torch.Tensor,
    boxes: torch.Tensor,
    image_shape: tuple[int, int],
    *,
    scale_xy: tuple[float, float] = (1.0, 1.0),
) -> torch.Tensor:
    """(N, C, H, W): each (C, M, M) RoI grid resampled into the image, 0 away from its box.

    Args:
        grids: (N, C, M, M) values on each RoI's grid (as ``roi_align(aligned=False)`` crops them).
        boxes: (N, 4) the RoIs (x1, y1, x2, y2) in the pixels of the image the grids were cropped
            from.
        image_shape: (H, W) of the output image.
        scale_xy: (sx, sy) size of the cropped-from image over the output image's (e.g. 0.5 when
            the network ran at half the resolution).
    """
    num, channels, size, _ = grids.shape
    out = grids.new_zeros((num, channels, int(image_shape[0]), int(image_shape[1])))
    for n, rows, cols, at in _box_regions(boxes, size, image_shape, scale_xy, grids.dtype, grids.device):
        out[n, :, rows[0]:rows[1], cols[0]:cols[1]] = _sample(grids[n:n + 1], at)
    return out


def paste_nocs_in_image(
    nocs: torch.Tensor,
    mask_probs: torch.Tensor,
    boxes: torch.Tensor,
    image_shape: tuple[int, int],
    *,
    scale_xy: tuple[float, float] = (1.0, 1.0),
    mask_threshold: float = 0.5,
    pasted_masks: torch.Tensor | None = None,
) -> torch.Tensor:
    """(N, 3, H, W) NOCS maps in the image, 0 where no mask cell contributes.

    Args:
        nocs: (N, 3, M, M) NOCS values on each RoI's grid.
        mask_probs: (N, 1, M, M) mask probabilities on the same grid.
        boxes: (N, 4) the RoIs, as for ``paste_in_image``.
        image_shape: (H, W) of the output image.
        scale_xy: as for ``paste_in_image``.
        mask_threshold: mask probability above which a grid cell (or pasted pixel) is the object.
        pasted_masks: optional (N, 1, H, W) masks already pasted; the maps are then also 0 where
            these are not above ``mask_threshold``.
    """
    num, _, size, _ = nocs.shape
    out = nocs.new_zeros((num, 3, int(image_shape[0]), int(image_shape[1])))
    weight = (mask_probs > mask_threshold).to(nocs.dtype)
    weighted = torch.cat([nocs * weight, weight], dim=1)
    for n, rows, cols, at in _box_regions(boxes, size, image_shape, scale_xy, nocs.dtype, nocs.device):
        pasted = _sample(weighted[n:n + 1], at)
        coverage = pasted[3]
        defined = coverage > 0
        if pasted_masks is not None:
            defined &= pasted_masks[n, 0, rows[0]:rows[1], cols[0]:cols[1]] > mask_threshold
        # Divide by the coverage itself (not a clamped one): a pixel touched by one cell with a
        # tiny bilinear weight still gets that cell's value.
        values = (pasted[:3] / torch.where(defined, coverage, torch.ones_like(coverage))).clamp_(0.0, 1.0)
        out[n, :, rows[0]:rows[1], cols[0]:cols[1]] = values * defined.to(values.dtype)
    return out
