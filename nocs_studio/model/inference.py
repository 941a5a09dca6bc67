"""Running a ``NocsRCNN`` on numpy images and reading its output back as numpy arrays."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class ImagePrediction:
    """The detections of one image, as numpy arrays at the input resolution.

    Attributes:
        boxes_xyxy: (N, 4) float32 boxes (x1, y1, x2, y2), pixels.
        class_ids: (N,) int64 class ids.
        scores: (N,) float32 class scores, descending.
        masks: (N, H, W) bool instance masks (mask probability > threshold).
        nocs: (N, H, W, 3) float32 NOCS maps in [0, 1], 0 outside each mask.
    """

    boxes_xyxy: np.ndarray
    class_ids: np.ndarray
    scores: np.ndarray
    masks: np.ndarray
    nocs: np.ndarray

    def __len__(self) -> int:
        return int(self.class_ids.shape[0])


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
    """Convert the model's eval-mode output dicts to ``ImagePrediction`` objects."""
    predictions = []
    for out in outputs:
        masks = (out["masks"][:, 0] > mask_threshold).cpu().numpy()
        nocs = np.ascontiguousarray(out["nocs"].permute(0, 2, 3, 1).float().cpu().numpy())
        nocs[~masks] = 0.0  # already so at the model's threshold; a stricter one trims further
        predictions.append(ImagePrediction(
            boxes_xyxy=out["boxes"].float().cpu().numpy(),
            class_ids=out["labels"].cpu().numpy().astype(np.int64),
            scores=out["scores"].float().cpu().numpy(),
            masks=masks,
            nocs=nocs,
        ))
    return predictions


@torch.inference_mode()
def predict(
    model: torch.nn.Module,
    rgbs: Sequence[np.ndarray],
    depths_m: Sequence[np.ndarray] | None = None,
    *,
    mask_threshold: float = 0.5,
) -> list[ImagePrediction]:
    """Run ``model`` (switched to eval mode) on a batch of RGB images (and depth, for 4 channels)."""
    config = getattr(model, "config", None)
    channels = config.input_channels if config is not None else 3
    device = next(model.parameters()).device
    depths = list(depths_m) if depths_m is not None else [None] * len(rgbs)
    if len(depths) != len(rgbs):
        raise ValueError(f"got {len(rgbs)} images but {len(depths)} depth maps")
    images = [image_tensor(rgb, depth, input_channels=channels).to(device) for rgb, depth in zip(rgbs, depths)]
    model.eval()
    return to_image_predictions(model(images), mask_threshold=mask_threshold)
