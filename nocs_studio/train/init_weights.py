"""Initial weights for a training run: another checkpoint, or torchvision's pretrained files.

The paper's schedule (``heads`` first, the ResNet frozen) assumes a pretrained network: the public
code starts from COCO-trained Mask R-CNN weights. ``load_initial_weights`` copies every tensor of a
file whose name and shape match the model, from

- a NOCS Studio checkpoint (fine-tuning, e.g. on annotated data after CAMERA training);
- a torchvision Mask R-CNN state dict (``maskrcnn_resnet50_fpn_coco-*.pth``: same module names;
  the class-specific predictors, sized for COCO's 91 classes, do not match and stay random);
- a torchvision ResNet state dict (``resnet50-*.pth``: ImageNet; loaded into the backbone body).

Files are read with ``torch.load(weights_only=True)``; nothing is downloaded.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from ..errors import DataError

RESNET_KEYS = ("conv1.weight", "layer1.0.conv1.weight")
BODY_PREFIX = "backbone.body."


def _state_dict(path: Path, *, expected_preset: str | None = None) -> dict:
    if not path.is_file():
        raise DataError(path, "no such weights file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt or unsafe files
        raise DataError(path, f"not a readable weights file: {str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__}") from None
    if isinstance(payload, dict) and payload.get("format") == "nocs-studio-model":
        from ..model.checkpoint import read_checkpoint

        checkpoint = read_checkpoint(path)
        preset = getattr(checkpoint.get("config"), "preset", None)
        if expected_preset is not None and preset is not None and preset != expected_preset:
            raise DataError(path, f"a checkpoint of the {preset!r} preset; this run trains {expected_preset!r}: most "
                            "of its tensors would not fit (start from a checkpoint of the same preset)")
        payload = checkpoint["state_dict"]
    elif isinstance(payload, dict) and isinstance(payload.get("model"), dict):  # torchvision reference scripts
        payload = payload["model"]
    if not isinstance(payload, dict) or not all(isinstance(v, torch.Tensor) for v in payload.values()):
        raise DataError(path, "holds no state dict (name -> tensor)")
    if any(key in payload for key in RESNET_KEYS):  # a bare ResNet: it is the backbone's body
        payload = {BODY_PREFIX + key: value for key, value in payload.items()}
    return payload


def load_initial_weights(model: torch.nn.Module, path: str | os.PathLike) -> dict:
    """Copy the file's tensors that match the model by name and shape; returns counts.

    A NOCS Studio checkpoint must be of the model's preset (another preset's tensors mostly do not
    fit, and a run that silently started from a third of them would be a different experiment);
    torchvision files load partially by design (their COCO predictors do not fit).

    Returns:
        ``{"loaded": n, "skipped_shape": n, "unused": n, "model_tensors": n}``.

    Raises:
        DataError: unreadable file, or one that matches none of the model's tensors.
    """
    path = Path(path)
    model_config = getattr(model, "config", None)
    source = _state_dict(path, expected_preset=getattr(model_config, "preset", None))
    own = model.state_dict()
    matching = {k: v for k, v in source.items() if k in own and v.shape == own[k].shape}
    skipped = sum(1 for k, v in source.items() if k in own and v.shape != own[k].shape)
    if not matching:
        raise DataError(path, "none of its tensors matches the model (another architecture or preset?)")
    model.load_state_dict(matching, strict=False)
    return {"loaded": len(matching), "skipped_shape": skipped, "unused": len(source) - len(matching) - skipped,
            "model_tensors": len(own)}
