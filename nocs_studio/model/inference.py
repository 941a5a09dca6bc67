"""Running a ``NocsRCNN`` on numpy images and reading its output back as numpy arrays.

The model's own eval-mode ``forward`` pastes every detection's mask and NOCS map over the whole
input image ((N, 1, H, W) and (N, 3, H, W) floats), which is what torchvision's interface promises.
``predict`` runs the same stages itself and pastes each detection only onto the window its paste
reaches (``nocs_paste.box_regions``): the same pixel values, box-sized arrays. On the ``cpu``
preset at 640x480 with 20 detections the full-image paste and its read-back cost more than the
network (measured in ``nocs-studio bench infer``).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import torch
from torchvision.models.detection.transform import resize_boxes

from ..detection import InstanceCrop
from .nocs_paste import box_regions, paste_crops, paste_nocs_crops


@dataclass(frozen=True)
class ImagePrediction:
    """The detections of one image, as numpy arrays at the input resolution.

    Attributes:
        boxes_xyxy: (N, 4) float32 boxes (x1, y1, x2, y2), pixels.
        class_ids: (N,) int64 class ids.
        scores: (N,) float32 class scores, descending.
        image_shape: (H, W) of the input image.
        crops: per detection, its mask (mask probability > threshold) and NOCS map (in [0, 1], 0
            outside the mask) on the window of the image its paste reaches.
        masks: (N, H, W) bool instance masks, expanded from ``crops`` on first use.
        nocs: (N, H, W, 3) float32 NOCS maps, expanded from ``crops`` on first use.
    """

    boxes_xyxy: np.ndarray
    class_ids: np.ndarray
    scores: np.ndarray
    image_shape: tuple[int, int]
    crops: tuple[InstanceCrop, ...]

    def __len__(self) -> int:
        return int(self.class_ids.shape[0])

    @cached_property
    def masks(self) -> np.ndarray:
        """(N, H, W) bool instance masks."""
        out = np.zeros((len(self.crops), *self.image_shape), dtype=bool)
        for n, crop in enumerate(self.crops):
            out[n][crop.window] = crop.mask
        return out

    @cached_property
    def nocs(self) -> np.ndarray:
        """(N, H, W, 3) float32 NOCS maps in [0, 1], 0 outside each mask."""
        out = np.zeros((len(self.crops), *self.image_shape, 3), dtype=np.float32)
        for n, crop in enumerate(self.crops):
            out[n][crop.window] = crop.nocs
        return out

    @classmethod
    def from_full(cls, boxes_xyxy: np.ndarray, class_ids: np.ndarray, scores: np.ndarray, masks: np.ndarray,
                  nocs: np.ndarray) -> ImagePrediction:
        """A prediction from full-size (N, H, W) masks and (N, H, W, 3) NOCS maps (each cropped to its mask)."""
        masks = np.asarray(masks, dtype=bool)
        return cls(
            boxes_xyxy=np.asarray(boxes_xyxy, np.float32),
            class_ids=np.asarray(class_ids, np.int64),
            scores=np.asarray(scores, np.float32),
            image_shape=(int(masks.shape[1]), int(masks.shape[2])),
            crops=tuple(InstanceCrop.of_full(m, n) for m, n in zip(masks, nocs)),
        )


def image_tensor(rgb: np.ndarray, depth_m: np.ndarray | None = None, *, input_channels: int = 3) -> torch.Tensor:
    """The model's input for one image: (C, H, W) float32, RGB in [0, 1] (+ depth in metres).

    Args:
        rgb: (H, W, 3) uint8 RGB.
        depth_m: (H, W) depth in metres; needed when ``input_channels`` is 4, ignored otherwise.
        input_channels: 3 or 4 (the model config's ``input_channels``).

    Raises:
        ValueError: on a wrong shape or dtype, or a missing depth for a 4-channel model.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    image = torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1))).float().div_(255.0)
    if input_channels == 3:
        return image
    if input_channels != 4:
        raise ValueError(f"input_channels must be 3 or 4, got {input_channels}")
    if depth_m is None:
        raise ValueError("this model takes depth as a 4th channel: pass depth_m")
    depth_m = np.asarray(depth_m, dtype=np.float32)
    if depth_m.shape != rgb.shape[:2]:
        raise ValueError(f"depth_m must be {rgb.shape[:2]}, got {depth_m.shape}")
    depth = torch.from_numpy(np.nan_to_num(depth_m, nan=0.0, posinf=0.0, neginf=0.0))
    return torch.cat([image, depth[None]], dim=0)


def to_image_predictions(outputs: Sequence[dict], *, mask_threshold: float = 0.5) -> list[ImagePrediction]:
    """Convert the model's eval-mode output dicts (full-size ``masks`` and ``nocs``) to ``ImagePrediction``s."""
    predictions = []
    for out in outputs:
        masks = (out["masks"][:, 0] > mask_threshold).cpu().numpy()
        nocs = out["nocs"].permute(0, 2, 3, 1).float().cpu().numpy()
        predictions.append(ImagePrediction.from_full(
            out["boxes"].float().cpu().numpy(), out["labels"].cpu().numpy(), out["scores"].float().cpu().numpy(),
            masks, nocs,
        ))
    return predictions


def _detections_on_network_grids(model: torch.nn.Module, images: list[torch.Tensor]) -> tuple[list[dict], list]:
    """``GeneralizedRCNN.forward`` in eval mode up to (not including) ``transform.postprocess``.

    Returns the roi heads' output per image (boxes in the network's resized image, ``masks``
    (N, 1, M, M) and ``nocs`` (N, 3, M, M) on each RoI's grid) and the network's image sizes.
    """
    batch, _ = model.transform(images)
    features = model.backbone(batch.tensors)
    if isinstance(features, torch.Tensor):
        features = OrderedDict([("0", features)])
    proposals, _ = model.rpn(batch, features)
    detections, _ = model.roi_heads(features, proposals, batch.image_sizes)
    return detections, batch.image_sizes


def _crops_on_host(mask_crops, nocs_crops, mask_threshold: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The crops as numpy: (h, w) bool masks and (h, w, 3) float32 NOCS maps.

    On a CPU each crop converts on its own (numpy shares the tensor's memory); on a GPU all go in
    one device-to-host copy, not two per detection (each copy is a sync).
    """
    if not mask_crops or mask_crops[0].device.type == "cpu":
        return ([(m[0] > mask_threshold).numpy() for m in mask_crops],
                [n.permute(1, 2, 0).float().contiguous().numpy() for n in nocs_crops])
    flat = torch.cat([torch.cat([(m[0] > mask_threshold).flatten().to(n.dtype), n.permute(1, 2, 0).flatten()])
                      for m, n in zip(mask_crops, nocs_crops)]).float().cpu().numpy()
    masks, maps, start = [], [], 0
    for m in mask_crops:
        h, w = m.shape[-2:]
        masks.append(flat[start:start + h * w].reshape(h, w) > 0.5)
        maps.append(flat[start + h * w:start + 4 * h * w].reshape(h, w, 3))
        start += 4 * h * w
    return masks, maps


def _image_prediction(result: dict, net_size, size: tuple[int, int], *, paste_threshold: float,
                      mask_threshold: float) -> ImagePrediction:
    """Paste one image's RoI grids onto their windows (as ``NocsTransform.postprocess`` does on the image)."""
    roi_boxes, mask_grid, nocs_grid = result["boxes"], result["masks"], result["nocs"]
    scale_xy = (net_size[1] / size[1], net_size[0] / size[0])
    regions = box_regions(roi_boxes, mask_grid.shape[-1], size, scale_xy=scale_xy)
    # A NOCS pixel is defined only where the pasted mask is (paste_nocs_in_image's pasted_masks),
    # and the mask is 0 outside its window: the mask's windows hold every nonzero NOCS pixel too.
    mask_crops = paste_crops(mask_grid, roi_boxes, regions, scale_xy=scale_xy)
    nocs_crops = paste_nocs_crops(nocs_grid, mask_grid, roi_boxes, regions, scale_xy=scale_xy,
                                  mask_threshold=paste_threshold, pasted_masks=mask_crops)
    crops = []
    for region, mask, nocs in zip(regions, *_crops_on_host(mask_crops, nocs_crops, mask_threshold)):
        if mask_threshold > paste_threshold:
            nocs[~mask] = 0.0  # the paste zeroed the rest at the model's threshold; a stricter one trims further
        crops.append(InstanceCrop((region[0], region[2]) if region is not None else (0, 0), size, mask, nocs))
    boxes = resize_boxes(roi_boxes, net_size, size)  # what GeneralizedRCNNTransform.postprocess returns
    return ImagePrediction(
        boxes_xyxy=boxes.float().cpu().numpy(),
        class_ids=result["labels"].cpu().numpy().astype(np.int64),
        scores=result["scores"].float().cpu().numpy(),
        image_shape=size,
        crops=tuple(crops),
    )


@torch.inference_mode()
def predict(
    model: torch.nn.Module,
    rgbs: Sequence[np.ndarray],
    depths_m: Sequence[np.ndarray] | None = None,
    *,
    mask_threshold: float = 0.5,
    min_score: float = 0.0,
    max_detections: int | None = None,
) -> list[ImagePrediction]:
    """Run ``model`` (switched to eval mode) on a batch of RGB images (and depth, for 4 channels).

    The outputs equal ``to_image_predictions(model(images))`` pixel for pixel, without the model's
    full-image paste of every detection (see the module docstring).

    Args:
        model: a ``NocsRCNN``.
        rgbs: (H, W, 3) uint8 images.
        depths_m: their (H, W) depth in metres (read by 4-channel models only).
        mask_threshold: mask probability above which a pixel is the object.
        min_score: detections scoring lower are not returned. Applied as the roi heads' score
            threshold for this call (when above the model's own), so the mask and NOCS heads never
            run on them; the detections at or above it are exactly those without it (a box is
            suppressed by the NMS or the top-N cap only through higher-scoring boxes).
        max_detections: if given (and below the model's own cap), at most this many detections
            per image for this call: the best-scoring ones, the same as the first of an
            uncapped call, before the mask and NOCS heads run.
    """
    config = getattr(model, "config", None)
    channels = config.input_channels if config is not None else 3
    device = next(model.parameters()).device
    depths = list(depths_m) if depths_m is not None else [None] * len(rgbs)
    if len(depths) != len(rgbs):
        raise ValueError(f"got {len(rgbs)} images but {len(depths)} depth maps")
    images = [image_tensor(rgb, depth, input_channels=channels).to(device) for rgb, depth in zip(rgbs, depths)]
    sizes = [(int(image.shape[-2]), int(image.shape[-1])) for image in images]
    model.eval()
    heads = model.roi_heads
    own_threshold, own_cap = heads.score_thresh, heads.detections_per_img
    # The roi heads keep float32 scores > threshold (compared in float32): the largest float32
    # below min_score keeps those >= min_score, as numpy compares them with it.
    below = float(np.nextafter(np.float32(min_score), np.float32(-np.inf)))
    heads.score_thresh = max(own_threshold, below)
    if max_detections is not None:
        if max_detections < 1:
            raise ValueError(f"max_detections must be at least 1, got {max_detections}")
        heads.detections_per_img = min(own_cap, int(max_detections))
    try:
        results, net_sizes = _detections_on_network_grids(model, images)
    finally:
        heads.score_thresh, heads.detections_per_img = own_threshold, own_cap
    paste_threshold = model.transform.mask_threshold
    return [_image_prediction(r, net_size, size, paste_threshold=paste_threshold, mask_threshold=mask_threshold)
            for r, net_size, size in zip(results, net_sizes, sizes)]
