"""``NocsTransform``: torchvision's detection transform, also resizing and pasting NOCS maps.

torchvision resizes ``boxes`` and ``masks`` with the image; this subclass does the same for the NOCS
map target (nearest neighbour, as the masks, so every coordinate stays one of the object's own
values). It pastes the predicted masks and NOCS maps back at the input resolution with
``nocs_paste`` (the exact inverse of the RoIAlign crop) instead of torchvision's
``paste_masks_in_image``, which is off by about half a pixel.
"""

from __future__ import annotations

import torch.nn.functional as F
from torchvision.models.detection.transform import GeneralizedRCNNTransform

from .nocs_paste import paste_in_image, paste_nocs_in_image


class NocsTransform(GeneralizedRCNNTransform):
    """Normalise, resize and batch images and targets; paste predictions back.

    Predictions gain ``nocs`` (N, 3, H, W) at the input resolution: the NOCS map of each detection,
    defined where its ``masks`` probability exceeds ``mask_threshold`` and 0 elsewhere.

    Args:
        *args, **kwargs: ``GeneralizedRCNNTransform`` arguments.
        mask_threshold: mask probability that delimits each detection's NOCS map.
    """

    def __init__(self, *args, mask_threshold: float = 0.5, **kwargs):
        super().__init__(*args, **kwargs)
        self.mask_threshold = float(mask_threshold)

    def resize(self, image, target=None):
        resized, target = super().resize(image, target)
        if target is not None and "nocs" in target and target["nocs"].shape[-2:] != resized.shape[-2:]:
            nocs = target["nocs"]
            target["nocs"] = F.interpolate(nocs[None].float(), size=resized.shape[-2:], mode="nearest")[0].to(nocs.dtype)
        return resized, target

    def postprocess(self, result, image_shapes, original_image_sizes):
        if self.training:
            return result
        # Take the RoI grids (and their boxes in the network's image) before the base class resizes
        # the boxes; paste them with the exact inverse of the crop (see ``nocs_paste``).
        grids = [(r.pop("masks", None), r.pop("nocs", None), r["boxes"]) for r in result]
        result = super().postprocess(result, image_shapes, original_image_sizes)
        for r, (mask_grid, nocs_grid, roi_boxes), net_size, size in zip(result, grids, image_shapes, original_image_sizes):
            if mask_grid is None:
                continue
            scale_xy = (net_size[1] / size[1], net_size[0] / size[0])
            r["masks"] = paste_in_image(mask_grid, roi_boxes, size, scale_xy=scale_xy)
            if nocs_grid is not None:
                r["nocs"] = paste_nocs_in_image(nocs_grid, mask_grid, roi_boxes, size, scale_xy=scale_xy,
                                                mask_threshold=self.mask_threshold, pasted_masks=r["masks"])
        return result

    @classmethod
    def extend(cls, base: GeneralizedRCNNTransform, **options) -> NocsTransform:
        """A ``NocsTransform`` with ``base``'s settings."""
        return cls(
            base.min_size, base.max_size, base.image_mean, base.image_std,
            size_divisible=base.size_divisible, fixed_size=base.fixed_size,
            _skip_resize=base._skip_resize, **options,
        )

