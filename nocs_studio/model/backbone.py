"""FPN backbones: a torchvision ResNet body (random weights) or an ImageNet EfficientNet-Lite0 body."""

from __future__ import annotations

from torch import nn
from torchvision.models import resnet
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.ops.feature_pyramid_network import FeaturePyramidNetwork, LastLevelMaxPool
from torchvision.ops.misc import FrozenBatchNorm2d

from .config import ModelConfig
from .norm import norm_factory
from .pretrained import EfficientNetLite, freeze

_RESNETS = {"resnet18": resnet.resnet18, "resnet34": resnet.resnet34, "resnet50": resnet.resnet50}
_STAGES = ("layer1", "layer2", "layer3", "layer4")
_RESNET_LEVELS = (("conv1", "bn1"), ("layer1",), ("layer2",), ("layer3",), ("layer4",))
"""ResNet modules by level: the stem (stride 2; its max pool has no weights), then one per stage."""


def feature_level_names(stages: int) -> list[str]:
    """Names of the FPN levels the RoI poolers read: '0'.. per stage (the extra 'pool' is RPN-only)."""
    return [str(i) for i in range(stages)]


class BodyWithFPN(nn.Module):
    """A body returning an ordered dict of feature maps '0'.., then an FPN over them.

    The same layout as torchvision's ``BackboneWithFPN`` (``body``, ``fpn``, ``out_channels``), so
    the state dict names of both read alike (``backbone.body.*``, ``backbone.fpn.*``).
    """

    def __init__(self, body: nn.Module, in_channels_list: list[int], out_channels: int, norm_layer=None):
        super().__init__()
        self.body = body
        self.fpn = FeaturePyramidNetwork(in_channels_list, out_channels, extra_blocks=LastLevelMaxPool(),
                                         norm_layer=norm_layer)
        self.out_channels = out_channels

    def forward(self, x):
        return self.fpn(self.body(x))


def build_backbone(config: ModelConfig) -> nn.Module:
    """Body + FPN, trainable but for ``config.backbone_frozen_levels`` and ``frozen_batch`` norms.

    Levels '0'.. (one per stage in ``config.backbone_stages``, strides 4, 8, 16(, 32)) plus 'pool'
    (the top level max-pooled). ResNet weights are random (``weights=None``: nothing is
    downloaded); ``backbone_weights="imagenet"`` loads the body from its installed package (a
    ``NocsError`` line when the package is missing). A 4-channel config gets a stem convolution
    that takes RGB + depth. The first ``config.backbone_frozen_levels`` levels are frozen (see
    ``pretrained.freeze``).
    """
    if config.backbone == "efficientnet_lite0":
        return _lite_backbone(config)
    if config.backbone_norm == "frozen_batch":
        body_norm = FrozenBatchNorm2d
    else:
        body_norm = norm_factory(config.backbone_norm) or nn.Identity
    body = _RESNETS[config.backbone](weights=None, norm_layer=body_norm)
    if config.input_channels != 3:
        stem = body.conv1
        body.conv1 = nn.Conv2d(
            config.input_channels, stem.out_channels, kernel_size=stem.kernel_size,
            stride=stem.stride, padding=stem.padding, bias=False,
        )
    # layer4's output width: 512 for the basic-block ResNets, 2048 for the bottleneck ones.
    top = body.layer4[-1]
    top_channels = (top.conv3 if hasattr(top, "conv3") else top.conv2).out_channels
    freeze(body, [name for level in _RESNET_LEVELS[: config.backbone_frozen_levels] for name in level])
    stages = config.backbone_stages  # the stages after the last returned one are dropped with the head
    in_channels_list = [top_channels // 8, top_channels // 4, top_channels // 2, top_channels][:stages]
    return BackboneWithFPN(
        body,
        return_layers={name: level for name, level in zip(_STAGES, feature_level_names(stages))},
        in_channels_list=in_channels_list,
        out_channels=config.fpn_channels,
        extra_blocks=LastLevelMaxPool(),
        norm_layer=norm_factory(config.fpn_norm),
    )


def _lite_backbone(config: ModelConfig) -> BodyWithFPN:
    body = EfficientNetLite(stages=config.backbone_stages, norm=config.backbone_norm,
                            in_channels=config.input_channels)
    if config.backbone_weights == "imagenet":
        body.load_imagenet()
    freeze(body, body.level_prefixes(config.backbone_frozen_levels))
    return BodyWithFPN(body, body.out_channels, config.fpn_channels, norm_layer=norm_factory(config.fpn_norm))
