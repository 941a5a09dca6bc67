"""``NocsRCNN``: torchvision's ``MaskRCNN`` with a NOCS head, and ``build_model`` for a config.

Same interface as torchvision's detection models: ``model(images, targets)`` returns the loss dict
while training (``loss_nocs`` added to Mask R-CNN's five), and in eval mode one dict per image with
``boxes``, ``labels``, ``scores``, ``masks`` (N, 1, H, W) probabilities and ``nocs`` (N, 3, H, W)
NOCS maps at the input resolution (valid where ``masks > 0.5``). Images are float tensors
(C, H, W) in [0, 1] (a 4th channel, when configured, is depth in metres). See ``NocsRoIHeads`` for
the NOCS targets.
"""

from __future__ import annotations

from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.mask_rcnn import MaskRCNN, MaskRCNNHeads, MaskRCNNPredictor
from torchvision.models.detection.rpn import RPNHead
from torchvision.ops import MultiScaleRoIAlign

from .backbone import build_backbone, feature_level_names
from .config import ModelConfig, model_config
from .nocs_head import NocsHead
from .norm import norm_factory
from .roi_heads import NocsRoIHeads
from .transform import NocsTransform

class NocsRCNN(MaskRCNN):
    """Mask R-CNN whose RoI heads also predict NOCS maps.

    Args:
        backbone: feature extractor with an ``out_channels`` attribute (e.g. a ResNet-FPN).
        num_classes: classes including the background (None when predictors are given).
        nocs_head: the ``NocsHead``.
        nocs_roi_pool: RoIAlign for the NOCS head (default: 14x14 over the same FPN levels as the
            mask branch's pooler, with its settings).
        nocs_mode, nocs_decoding, symmetric_class_ids, symmetry_steps, nocs_loss_weight: see
            ``NocsRoIHeads``.
        mask_threshold: mask probability delimiting each detection's pasted NOCS map.
        **maskrcnn_options: torchvision ``MaskRCNN`` arguments.
    """

    def __init__(
        self,
        backbone,
        num_classes=None,
        *,
        nocs_head: NocsHead,
        nocs_roi_pool: MultiScaleRoIAlign | None = None,
        nocs_mode: str = "bins",
        nocs_decoding: str = "bin_centre",
        symmetric_class_ids: tuple[int, ...] = (),
        symmetry_steps: int = 6,
        nocs_loss_weight: float = 1.0,
        mask_threshold: float = 0.5,
        **maskrcnn_options,
    ):
        super().__init__(backbone, num_classes, **maskrcnn_options)
        if nocs_roi_pool is None:
            mask_pool = self.roi_heads.mask_roi_pool
            nocs_roi_pool = MultiScaleRoIAlign(featmap_names=list(mask_pool.featmap_names), output_size=14,
                                               sampling_ratio=mask_pool.sampling_ratio)
        self.roi_heads = NocsRoIHeads.extend(
            self.roi_heads,
            nocs_roi_pool=nocs_roi_pool,
            nocs_head=nocs_head,
            nocs_mode=nocs_mode,
            nocs_decoding=nocs_decoding,
            symmetric_class_ids=symmetric_class_ids,
            symmetry_steps=symmetry_steps,
            nocs_loss_weight=nocs_loss_weight,
        )
        self.transform = NocsTransform.extend(self.transform, mask_threshold=mask_threshold)


def build_model(config: ModelConfig | str = "cpu", **overrides) -> NocsRCNN:
    """A randomly initialised ``NocsRCNN`` for a config or preset name (nothing is downloaded).

    Args:
        config: a ``ModelConfig`` or a preset name (``paper``, ``cpu``).
        **overrides: config fields to change (e.g. ``min_size=96, max_size=128``).

    Returns:
        The model in training mode, with its config as ``model.config``.
    """
    if isinstance(config, str):
        config = model_config(config, **overrides)
    elif overrides:
        config = config.replace(**overrides)
    channels, num_classes = config.fpn_channels, config.num_classes
    anchor_generator = AnchorGenerator(
        sizes=tuple((size,) for size in config.anchor_sizes),
        aspect_ratios=(tuple(config.anchor_aspect_ratios),) * len(config.anchor_sizes),
    )
    levels = feature_level_names(config.backbone_stages)
    mask_channels = config.mask_head_channels
    model = NocsRCNN(
        build_backbone(config),
        None,
        nocs_head=NocsHead.from_config(config),
        nocs_mode=config.nocs_mode,
        nocs_decoding=config.nocs_decoding,
        symmetric_class_ids=config.symmetric_class_ids,
        symmetry_steps=config.symmetry_steps,
        nocs_loss_weight=config.nocs_loss_weight,
        min_size=config.min_size,
        max_size=config.max_size,
        image_mean=list(config.normalisation_mean),
        image_std=list(config.normalisation_std),
        rpn_anchor_generator=anchor_generator,
        rpn_head=RPNHead(channels, anchor_generator.num_anchors_per_location()[0]),
        rpn_pre_nms_top_n_train=config.rpn_pre_nms_top_n_train,
        rpn_pre_nms_top_n_test=config.rpn_pre_nms_top_n_test,
        rpn_post_nms_top_n_train=config.rpn_post_nms_top_n_train,
        rpn_post_nms_top_n_test=config.rpn_post_nms_top_n_test,
        rpn_batch_size_per_image=config.rpn_batch_size_per_image,
        box_roi_pool=MultiScaleRoIAlign(featmap_names=levels, output_size=7, sampling_ratio=2),
        box_head=TwoMLPHead(channels * 7 * 7, config.box_representation_size),
        box_predictor=FastRCNNPredictor(config.box_representation_size, num_classes),
        box_score_thresh=config.box_score_thresh,
        box_nms_thresh=config.box_nms_thresh,
        box_detections_per_img=config.box_detections_per_img,
        box_batch_size_per_image=config.box_batch_size_per_image,
        box_positive_fraction=config.box_positive_fraction,
        mask_roi_pool=MultiScaleRoIAlign(featmap_names=levels, output_size=14, sampling_ratio=2),
        mask_head=MaskRCNNHeads(channels, (mask_channels,) * config.mask_head_layers, 1,
                                norm_layer=norm_factory(config.head_norm)),
        mask_predictor=MaskRCNNPredictor(mask_channels, mask_channels, num_classes),
    )
    model.config = config
    return model
