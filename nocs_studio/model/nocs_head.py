"""The NOCS head: three branches (x, y, z), each convolutions -> 2x deconv -> per-class outputs.

As in the paper: RoIAlign features (14x14), per branch ``layers`` x (conv3x3 + norm + ReLU), a
stride-2 deconvolution to 28x28 and a 1x1 convolution to ``num_classes x K`` channels (K = B bin
logits, or K = 1 regressed value). Only the channels of one class per RoI are ever used (the GT
class while training, the predicted one at inference), so the last 1x1 convolution is evaluated for
that class alone: mathematically the same as the full convolution followed by a selection, with
K instead of ``num_classes x K`` output maps per RoI (7x less memory for the NOCS classes).
"""

from __future__ import annotations

import torch
from torch import nn
from torchvision.ops.misc import Conv2dNormActivation

from .config import ModelConfig
from .norm import norm_factory


class NocsBranch(nn.Module):
    """One coordinate's branch.

    Args:
        in_channels: channels of the RoI features.
        channels: channels of the branch's convolutions.
        layers: number of conv3x3 + norm + ReLU layers.
        norm: ``batch``, ``group`` or ``none``.
        num_classes: classes including the background (the per-class output groups).
        outputs_per_class: K, the outputs per class and pixel (bins, or 1 for regression).
    """

    def __init__(self, in_channels: int, *, channels: int, layers: int, norm: str, num_classes: int,
                 outputs_per_class: int):
        super().__init__()
        norm_layer = norm_factory(norm)
        blocks: list[nn.Module] = []
        for i in range(layers):
            blocks.append(Conv2dNormActivation(in_channels if i == 0 else channels, channels, kernel_size=3,
                                               norm_layer=norm_layer))
        blocks += [nn.ConvTranspose2d(channels if layers else in_channels, channels, 2, stride=2), nn.ReLU(inplace=True)]
        self.features = nn.Sequential(*blocks)
        self.predictor = nn.Conv2d(channels, num_classes * outputs_per_class, 1)
        self.num_classes = num_classes
        self.outputs_per_class = outputs_per_class
        for module in self.modules():
            if isinstance(module, (nn.Conv2d, nn.ConvTranspose2d)):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
                if module.bias is not None:
                    nn.init.zeros_(module.bias)

    def forward(self, roi_features: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """(N, K, 2S, 2S) outputs of class ``labels[n]`` for (N, C_in, S, S) RoI features."""
        features = self.features(roi_features)
        k, channels = self.outputs_per_class, features.shape[1]
        weight = self.predictor.weight.view(self.num_classes, k, channels)[labels]
        bias = self.predictor.bias.view(self.num_classes, k)[labels]
        return torch.einsum("nkc,ncxy->nkxy", weight, features) + bias[:, :, None, None]


class NocsHead(nn.Module):
    """The x, y and z branches; ``forward(features, labels) -> (N, 3, K, M, M)``.

    Args:
        in_channels: channels of the RoI features.
        channels: channels of each branch.
        layers: conv layers per branch.
        norm: normalisation of the branches.
        num_classes: classes including the background.
        outputs_per_class: K (bins in ``bins`` mode, 1 in ``regression`` mode).
    """

    def __init__(self, in_channels: int, *, channels: int, layers: int, norm: str, num_classes: int,
                 outputs_per_class: int):
        super().__init__()
        options = dict(channels=channels, layers=layers, norm=norm, num_classes=num_classes,
                       outputs_per_class=outputs_per_class)
        self.x = NocsBranch(in_channels, **options)
        self.y = NocsBranch(in_channels, **options)
        self.z = NocsBranch(in_channels, **options)

    @classmethod
    def from_config(cls, config: ModelConfig) -> NocsHead:
        """The head a config describes, on RoI features of ``config.fpn_channels`` channels."""
        return cls(
            config.fpn_channels,
            channels=config.nocs_head_channels,
            layers=config.nocs_head_layers,
            norm=config.nocs_norm,
            num_classes=config.num_classes,
            outputs_per_class=config.nocs_bins if config.nocs_mode == "bins" else 1,
        )

    def forward(self, roi_features: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """(N, 3, K, M, M): per axis, the outputs of class ``labels[n]`` for RoI ``n``."""
        return torch.stack([self.x(roi_features, labels), self.y(roi_features, labels),
                            self.z(roi_features, labels)], dim=1)
