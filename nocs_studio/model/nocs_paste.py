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

``paste_crops`` / ``paste_nocs_crops`` give the same values on each RoI's window of the image only
(``box_regions``): a paste is exactly 0 outside that window, and inference needs no more (the full
image per detection costs N x H x W floats per frame; the window is box-sized).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F


Region = tuple[int, int, int, int]
"""(row0, row1, col0, col1): the image pixels rows[row0:row1], cols[col0:col1] a RoI's paste touches."""


def box_regions(boxes: torch.Tensor, size: int, image_shape: tuple[int, int], *,
                scale_xy: tuple[float, float] = (1.0, 1.0)) -> list[Region | None]:
    """Per RoI, the output pixels its (size x size) grid reaches when pasted (None: none of them).

    Outside this window a paste is exactly 0 (every sample lies over a cell away from the grid),
    so pasting only the window loses nothing.

    Args:
        boxes: (N, 4) the RoIs (x1, y1, x2, y2) in the pixels of the image the grids were cropped from.
        size: the grids' side M.
        image_shape: (H, W) of the output image.
        scale_xy: as for ``paste_in_image``.
    """
    height, width = int(image_shape[0]), int(image_shape[1])
    sx, sy = float(scale_xy[0]), float(scale_xy[1])
    regions: list[Region | None] = []
    for x1, y1, x2, y2 in boxes.tolist():
        cell_w, cell_h = _cell(x1, x2, size), _cell(y1, y2, size)
        cols = _pixels_touching(x1, cell_w, size, sx, width)
        rows = _pixels_touching(y1, cell_h, size, sy, height)
        regions.append(None if cols is None or rows is None else (*rows, *cols))
    return regions


def _cell(start: float, stop: float, size: int) -> float:
    # roi_align(aligned=False) treats RoIs narrower than one pixel as one pixel wide.
    return max(stop - start, 1.0) / size


def _pixels_touching(start: float, cell: float, size: int, scale: float, limit: int) -> tuple[int, int] | None:
    """[first, last + 1) output pixels whose sample lies within one cell of the grid (else all 0)."""
    low = (start - 0.5 * cell + 0.5) / scale - 0.5
    high = (start + (size + 0.5) * cell + 0.5) / scale - 0.5
    first, last = max(0, math.floor(low)), min(limit, math.ceil(high) + 1)
    return (first, last) if first < last else None


def _sampling_grid(box, size: int, region: Region, scale_xy, dtype, device) -> torch.Tensor:
    """grid_sample's (1, h, w, 2) positions on a RoI's grid of the pixels of ``region``."""
    x1, y1, x2, y2 = box
    sx, sy = float(scale_xy[0]), float(scale_xy[1])
    cell_w, cell_h = _cell(x1, x2, size), _cell(y1, y2, size)
    row0, row1, col0, col1 = region
    # Output pixel u -> cropped-image coordinate (u + 0.5) s - 0.5 -> grid_sample's [-1, 1].
    gx = (((torch.arange(col0, col1, dtype=dtype, device=device) + 0.5) * sx - 0.5 - x1) / cell_w) * (2.0 / size) - 1.0
    gy = (((torch.arange(row0, row1, dtype=dtype, device=device) + 0.5) * sy - 0.5 - y1) / cell_h) * (2.0 / size) - 1.0
    return torch.stack(torch.meshgrid(gx, gy, indexing="xy"), dim=-1)[None]


def _sample(grid: torch.Tensor, at: torch.Tensor) -> torch.Tensor:
    return F.grid_sample(grid, at, mode="bilinear", padding_mode="zeros", align_corners=False)[0]


def paste_crops(
    grids: torch.Tensor,
    boxes: torch.Tensor,
    regions: Sequence[Region | None],
    *,
    scale_xy: tuple[float, float] = (1.0, 1.0),
) -> list[torch.Tensor]:
    """Each (C, M, M) RoI grid resampled onto its region's pixels: (C, h, w) per RoI.

    The values are those ``paste_in_image`` puts there; a None region gives a (C, 0, 0) crop.

    Args:
        grids: (N, C, M, M) values on each RoI's grid.
        boxes: (N, 4) the RoIs, as for ``paste_in_image``.
        regions: per RoI, the output pixels to fill (usually ``box_regions``' for the same grids).
        scale_xy: as for ``paste_in_image``.
    """
    size = grids.shape[-1]
    crops = []
    for n, (box, region) in enumerate(zip(boxes.tolist(), regions)):
        if region is None:
            crops.append(grids.new_zeros((grids.shape[1], 0, 0)))
            continue
        crops.append(_sample(grids[n:n + 1], _sampling_grid(box, size, region, scale_xy, grids.dtype, grids.device)))
    return crops


def paste_nocs_crops(
    nocs: torch.Tensor,
    mask_probs: torch.Tensor,
    boxes: torch.Tensor,
    regions: Sequence[Region | None],
    *,
    scale_xy: tuple[float, float] = (1.0, 1.0),
    mask_threshold: float = 0.5,
    pasted_masks: Sequence[torch.Tensor] | None = None,
) -> list[torch.Tensor]:
    """NOCS maps on each RoI's region: (3, h, w) per RoI, the values ``paste_nocs_in_image`` gives.

    Args:
        nocs: (N, 3, M, M) NOCS values on each RoI's grid.
        mask_probs: (N, 1, M, M) mask probabilities on the same grid.
        boxes: (N, 4) the RoIs, as for ``paste_in_image``.
        regions: per RoI, the output pixels to fill.
        scale_xy: as for ``paste_in_image``.
        mask_threshold: mask probability above which a grid cell (or pasted pixel) is the object.
        pasted_masks: optional per RoI (1, h, w) mask crops on the same regions; the maps are then
            also 0 where these are not above ``mask_threshold``.
    """
    size = nocs.shape[-1]
    weight = (mask_probs > mask_threshold).to(nocs.dtype)
    weighted = torch.cat([nocs * weight, weight], dim=1)
    crops = []
    for n, (box, region) in enumerate(zip(boxes.tolist(), regions)):
        if region is None:
            crops.append(nocs.new_zeros((3, 0, 0)))
            continue
        pasted = _sample(weighted[n:n + 1], _sampling_grid(box, size, region, scale_xy, nocs.dtype, nocs.device))
        coverage = pasted[3]
        defined = coverage > 0
        if pasted_masks is not None:
            defined &= pasted_masks[n][0] > mask_threshold
        # Divide by the coverage itself (not a clamped one): a pixel touched by one cell with a
        # tiny bilinear weight still gets that cell's value.
        values = (pasted[:3] / torch.where(defined, coverage, torch.ones_like(coverage))).clamp_(0.0, 1.0)
        crops.append(values * defined.to(values.dtype))
    return crops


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
    regions = box_regions(boxes, size, image_shape, scale_xy=scale_xy)
    for n, (region, crop) in enumerate(zip(regions, paste_crops(grids, boxes, regions, scale_xy=scale_xy))):
        if region is not None:
            out[n, :, region[0]:region[1], region[2]:region[3]] = crop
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
    regions = box_regions(boxes, size, image_shape, scale_xy=scale_xy)
    mask_crops = None
    if pasted_masks is not None:
        mask_crops = [pasted_masks[n, :, r[0]:r[1], r[2]:r[3]] if r is not None else None
                      for n, r in enumerate(regions)]
    crops = paste_nocs_crops(nocs, mask_probs, boxes, regions, scale_xy=scale_xy, mask_threshold=mask_threshold,
                             pasted_masks=mask_crops)
    for n, (region, crop) in enumerate(zip(regions, crops)):
        if region is not None:
            out[n, :, region[0]:region[1], region[2]:region[3]] = crop
    return out
