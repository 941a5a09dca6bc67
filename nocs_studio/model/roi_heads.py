"""``NocsRoIHeads``: torchvision's ``RoIHeads`` (box + mask) extended by the NOCS head.

The box and mask branches run unchanged (``super().forward``). The NOCS branch then pools 14x14
RoI features for the same RoIs the mask branch uses: while training, the positive RoIs of the very
sample the box and mask losses used (captured from ``select_training_samples``); at inference, the
final detections, with the predicted class selecting the output channels.

Training targets (per image dict, besides torchvision's ``boxes``, ``labels``, ``masks``):

- ``nocs``: (3, H, W) float NOCS map of the image in [0, 1] (meaningful inside the instance masks);
  absent for images without NOCS labels (COCO-style), which then add no NOCS loss;
- ``has_nocs`` (optional): a bool scalar (the whole image) or (G,) per instance; False skips the
  NOCS loss for that image or instance.

Inference adds ``nocs`` (N, 3, 28, 28) per image; ``NocsTransform.postprocess`` pastes it onto the image
(``model.inference.predict`` pastes it onto per-detection windows instead).
"""

from __future__ import annotations

import torch
from torchvision.models.detection.roi_heads import RoIHeads
from torchvision.ops import MultiScaleRoIAlign

from .nocs_coding import decode_nocs
from .nocs_head import NocsHead
from .nocs_loss import nocs_loss
from .nocs_targets import crop_nocs_targets


class NocsRoIHeads(RoIHeads):
    """Box, mask and NOCS heads.

    Args:
        *args, **kwargs: torchvision ``RoIHeads`` arguments (box and mask parts).
        nocs_roi_pool: RoIAlign of the NOCS features (14x14 by default, like the mask branch).
        nocs_head: the ``NocsHead``.
        nocs_mode: ``bins`` or ``regression``.
        nocs_decoding: ``bin_centre`` or ``expectation`` (``bins`` mode).
        symmetric_class_ids: classes with the symmetry loss.
        symmetry_steps: rotations tried by the symmetry loss.
        nocs_loss_weight: weight of ``loss_nocs``.
    """

    def __init__(
        self,
        *args,
        nocs_roi_pool: MultiScaleRoIAlign,
        nocs_head: NocsHead,
        nocs_mode: str = "bins",
        nocs_decoding: str = "bin_centre",
        symmetric_class_ids: tuple[int, ...] = (),
        symmetry_steps: int = 6,
        nocs_loss_weight: float = 1.0,
        **kwargs,
    ):
        super().__init__(*args, **kwargs)
        self.nocs_roi_pool = nocs_roi_pool
        self.nocs_head = nocs_head
        self.nocs_mode = nocs_mode
        self.nocs_decoding = nocs_decoding
        self.symmetric_class_ids = tuple(int(c) for c in symmetric_class_ids)
        self.symmetry_steps = int(symmetry_steps)
        self.nocs_loss_weight = float(nocs_loss_weight)
        self._training_sample: tuple | None = None

    @classmethod
    def extend(cls, base: RoIHeads, **nocs_options) -> NocsRoIHeads:
        """A ``NocsRoIHeads`` with ``base``'s box and mask parts and settings plus a NOCS head."""
        heads = cls(
            base.box_roi_pool,
            base.box_head,
            base.box_predictor,
            base.proposal_matcher.high_threshold,
            base.proposal_matcher.low_threshold,
            base.fg_bg_sampler.batch_size_per_image,
            base.fg_bg_sampler.positive_fraction,
            base.box_coder.weights,
            base.score_thresh,
            base.nms_thresh,
            base.detections_per_img,
            mask_roi_pool=base.mask_roi_pool,
            mask_head=base.mask_head,
            mask_predictor=base.mask_predictor,
            **nocs_options,
        )
        heads.box_coder.bbox_xform_clip = base.box_coder.bbox_xform_clip
        return heads

    def select_training_samples(self, proposals, targets):
        # Keep the sample so the NOCS branch trains on the same RoIs as the box and mask losses.
        sample = super().select_training_samples(proposals, targets)
        self._training_sample = sample
        return sample

    def forward(self, features, proposals, image_shapes, targets=None):
        result, losses = super().forward(features, proposals, image_shapes, targets)
        if self.training:
            sample, self._training_sample = self._training_sample, None
            losses["loss_nocs"] = self.nocs_loss_weight * self._training_loss(features, image_shapes, targets, sample)
        else:
            self._add_nocs_predictions(features, image_shapes, result)
        return result, losses

    def _training_loss(self, features, image_shapes, targets, sample) -> torch.Tensor:
        sampled_proposals, matched_idxs, labels, _ = sample
        positives = [torch.where(image_labels > 0)[0] for image_labels in labels]
        rois = [boxes[pos] for boxes, pos in zip(sampled_proposals, positives)]
        roi_labels = torch.cat([image_labels[pos] for image_labels, pos in zip(labels, positives)])
        head_output = self.nocs_head(self.nocs_roi_pool(features, rois, image_shapes), roi_labels)
        size = head_output.shape[-1]
        roi_targets, roi_valid = [], []
        for target, boxes, matched in zip(targets, rois, (m[pos] for m, pos in zip(matched_idxs, positives))):
            if "nocs" in target:
                nocs_targets, valid = crop_nocs_targets(target["nocs"], target["masks"], boxes, matched, size)
                has_nocs = target.get("has_nocs")
                if has_nocs is not None:
                    has_nocs = torch.as_tensor(has_nocs, dtype=torch.bool, device=valid.device)
                    labelled = has_nocs.expand(matched.shape) if has_nocs.dim() == 0 else has_nocs[matched]
                    valid = valid & labelled[:, None, None]
            else:  # no NOCS labels in this image: its RoIs run, with no valid pixel
                nocs_targets = boxes.new_zeros((boxes.shape[0], 3, size, size))
                valid = torch.zeros((boxes.shape[0], size, size), dtype=torch.bool, device=boxes.device)
            roi_targets.append(nocs_targets)
            roi_valid.append(valid)
        return nocs_loss(
            head_output,
            torch.cat(roi_targets),
            torch.cat(roi_valid),
            roi_labels,
            mode=self.nocs_mode,
            symmetric_class_ids=self.symmetric_class_ids,
            symmetry_steps=self.symmetry_steps,
        )

    def _add_nocs_predictions(self, features, image_shapes, result) -> None:
        boxes = [r["boxes"] for r in result]
        labels = [r["labels"] for r in result]
        roi_features = self.nocs_roi_pool(features, boxes, image_shapes)
        head_output = self.nocs_head(roi_features, torch.cat(labels))
        nocs = decode_nocs(head_output, mode=self.nocs_mode, decoding=self.nocs_decoding)
        for r, image_nocs in zip(result, nocs.split([len(b) for b in boxes])):
            r["nocs"] = image_nocs
