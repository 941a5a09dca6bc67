"""ResNet-FPN backbones built from torchvision parts, without pretrained weights."""

from __future__ import annotations

from torch import nn
from torchvision.models import resnet
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.ops.feature_pyramid_network import LastLevelMaxPool

from .config import ModelConfig
from .norm import norm_factory

_RESNETS = {"resnet18": resnet.resnet18, "resnet34": resnet.resnet34, "resnet50": resnet.resnet50}
_STAGES = ("layer1", "layer2", "layer3", "layer4")


def feature_level_names(stages: int) -> list[str]:
    """Names of the FPN levels the RoI poolers read: '0'.. per stage (the extra 'pool' is RPN-only)."""
    return [str(i) for i in range(stages)]


def build_backbone(config: ModelConfig) -> BackboneWithFPN:
    """ResNet body + FPN, all layers trainable.

    Levels '0'.. (one per stage in ``config.backbone_stages``, strides 4, 8, 16(, 32)) plus 'pool'
    (the top level max-pooled). Weights are random (``weights=None``): nothing is downloaded. A
    4-channel config gets a stem convolution that takes RGB + depth.
    """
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
