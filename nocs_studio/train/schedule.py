"""The staged schedule: which layers train and the learning rate at each step."""

from __future__ import annotations

from .config import TrainConfig

RES4_PLUS = ("backbone.body.layer3.", "backbone.body.layer4.")
"""torchvision's ``layer3`` / ``layer4`` are ResNet stages 4 and 5 (the paper's res4, res5)."""


def stage_at(config: TrainConfig, step: int) -> int:
    """Index of the stage that step ``step`` (0-based) belongs to; the last stage past the end."""
    end = 0
    for index, stage in enumerate(config.stages):
        end += stage.steps
        if step < end:
            return index
    return len(config.stages) - 1


def learning_rate(config: TrainConfig, step: int) -> float:
    """The stage's rate, ramped linearly over the first ``warmup_steps`` steps of the run."""
    lr = config.stages[stage_at(config, step)].lr
    if config.warmup_steps > 0 and step < config.warmup_steps:
        lr *= (step + 1) / config.warmup_steps
    return lr


def is_trainable(name: str, layers: str) -> bool:
    """Whether parameter ``name`` trains in a stage of ``layers`` (``heads``, ``res4+``, ``all``).

    ``heads`` trains everything after the ResNet body (FPN, RPN and the RoI heads), as the public
    code's ``heads`` stage; ``res4+`` adds ResNet stages 4 and 5.
    """
    if layers == "all" or not name.startswith("backbone.body."):
        return True
    return layers == "res4+" and name.startswith(RES4_PLUS)


def set_trainable(model, layers: str) -> int:
    """Set ``requires_grad`` for a stage; returns the number of trainable parameter tensors.

    BatchNorm layers in the frozen part are switched to eval mode too, so that their running
    statistics (pretrained ones, typically) are not overwritten by batch-2 statistics while their
    weights are frozen (the public code's ``TRAIN_BN = False``). Call again after ``model.train()``.
    """
    from torch.nn.modules.batchnorm import _BatchNorm

    count = 0
    for name, parameter in model.named_parameters():
        parameter.requires_grad_(is_trainable(name, layers))
        count += parameter.requires_grad
    for name, module in model.named_modules():
        if isinstance(module, _BatchNorm):
            module.train(model.training and is_trainable(name + ".weight", layers))
    return count
