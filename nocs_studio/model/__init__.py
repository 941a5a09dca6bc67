"""NOCS R-CNN in PyTorch: torchvision's Mask R-CNN extended by the NOCS head.

Public names are re-exported here and resolved on first use, so that ``ModelConfig`` and the
presets are available without importing torch (the CLI lists them cheaply).

Modules:

- ``config``: ``ModelConfig``, ``PRESETS`` (``paper``, ``cpu``), ``model_config``;
- ``nocs_rcnn``: ``NocsRCNN`` (a ``MaskRCNN``) and ``build_model``;
- ``backbone``: ResNet-FPN backbones; ``norm``: normalisation layers by name;
- ``roi_heads``: ``NocsRoIHeads`` (torchvision ``RoIHeads`` + the NOCS branch);
- ``nocs_head``: ``NocsHead`` (x, y, z branches); ``nocs_loss``: its loss (bins or soft-L1,
  symmetry-aware); ``nocs_targets``: GT NOCS cropped to RoIs; ``nocs_coding``: bins <-> values;
- ``transform``: ``NocsTransform`` (resize NOCS targets, paste predictions); ``nocs_paste``: the
  paste-back;
- ``inference``: numpy images in, ``ImagePrediction`` (masks, NOCS maps as numpy) out;
- ``checkpoint``: ``save_checkpoint``, ``load_checkpoint``, ``load_weights_into``, ``read_checkpoint``.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "ModelConfig": "config",
    "PRESETS": "config",
    "model_config": "config",
    "NocsRCNN": "nocs_rcnn",
    "build_model": "nocs_rcnn",
    "NocsRoIHeads": "roi_heads",
    "NocsHead": "nocs_head",
    "nocs_loss": "nocs_loss",
    "crop_nocs_targets": "nocs_targets",
    "decode_nocs": "nocs_coding",
    "nocs_to_bins": "nocs_coding",
    "bin_centres": "nocs_coding",
    "NocsTransform": "transform",
    "paste_in_image": "nocs_paste",
    "paste_nocs_in_image": "nocs_paste",
    "ImagePrediction": "inference",
    "image_tensor": "inference",
    "predict": "inference",
    "to_image_predictions": "inference",
    "LoadedCheckpoint": "checkpoint",
    "save_checkpoint": "checkpoint",
    "load_checkpoint": "checkpoint",
    "load_weights_into": "checkpoint",
    "read_checkpoint": "checkpoint",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
