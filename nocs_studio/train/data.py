"""Training samples: frames of several NOCS datasets, mixed by weight, augmented, as model targets.

Every sample is a pure function of (seed, global sample index): the index seeds the choice of the
source, of the frame within it and of the augmentation. So the data "sampler state" of a run is
just the number of samples drawn, a resumed run sees exactly the samples the uninterrupted one
would have, DDP ranks draw disjoint indices, and data loader workers need no shared state.

Source weights: a source with an explicit ``weight`` keeps it; the others share their kind's
default (CAMERA:REAL:COCO = 3:1:1) in proportion to their frame counts. Only the kinds given take
part (e.g. CAMERA alone, or CAMERA:REAL = 3:1).
"""

from __future__ import annotations

import numpy as np
import torch

from ..errors import NocsError
from ..frames import Frame
from .augment import augment_sample, photometric_augment
from .config import DEFAULT_KIND_WEIGHTS, SourceSpec, TrainConfig

MIN_INSTANCE_PIXELS = 16
"""Instances with fewer visible pixels (after augmentation) are not training targets."""

MAX_DRAWS = 20
"""Frames tried per sample before giving up on finding one with a labelled object."""


def source_weights(specs: tuple[SourceSpec, ...], frame_counts: list[int]) -> np.ndarray:
    """Normalised sampling probability per source (see the module docstring)."""
    weights = np.zeros(len(specs))
    for kind, default in DEFAULT_KIND_WEIGHTS.items():
        members = [i for i, s in enumerate(specs) if s.kind == kind and s.weight is None]
        total = sum(frame_counts[i] for i in members)
        for i in members:
            weights[i] = default * frame_counts[i] / total
    for i, spec in enumerate(specs):
        if spec.weight is not None:
            weights[i] = spec.weight
    return weights / weights.sum()


def frame_target(frame: Frame, *, use_nocs: bool, rng: np.random.Generator | None, config: TrainConfig,
                 input_channels: int = 3):
    """(image tensor, target dict) of a labelled frame, augmented when ``rng`` is given; None if no object.

    The target holds ``boxes`` (G, 4) xyxy, ``labels``, ``masks`` (G, H, W) uint8 and, when the
    frame has NOCS labels and ``use_nocs``, ``nocs`` (3, H, W).
    """
    from ..model.inference import image_tensor

    objects = [inst for inst in (frame.gt.objects() if frame.gt else ()) if inst.mask.any()]
    if not objects:
        return None
    masks = np.stack([inst.mask for inst in objects])
    nocs = objects[0].nocs if use_nocs else None
    rgb, depth = frame.rgb, frame.depth_m
    if rng is not None:
        rgb, masks, nocs, depth = augment_sample(
            rgb, masks, nocs, depth if input_channels == 4 else None, rng,
            gamma_range=config.gamma_range, gain_range=config.gain_range, rotation_deg=config.rotation_deg,
        )
        if config.photometric:  # after the paper's draws: a config without it samples as before
            rgb = photometric_augment(rgb, rng)
    keep = masks.reshape(len(masks), -1).sum(axis=1) >= MIN_INSTANCE_PIXELS
    if not keep.any():
        return None
    masks = masks[keep]
    labels = [inst.class_id for inst, k in zip(objects, keep) if k]
    boxes = []
    for mask in masks:
        rows, cols = np.nonzero(mask)
        boxes.append([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1])
    target = {
        "boxes": torch.tensor(boxes, dtype=torch.float32),
        "labels": torch.tensor(labels, dtype=torch.int64),
        "masks": torch.from_numpy(masks.astype(np.uint8)),
    }
    if nocs is not None:
        target["nocs"] = torch.from_numpy(np.ascontiguousarray(np.asarray(nocs, np.float32).transpose(2, 0, 1)))
    return image_tensor(rgb, depth, input_channels=input_channels), target


def open_source(spec: SourceSpec):
    """The frames of one source: a NOCS-layout dataset, or (a ``.json`` path) COCO annotations."""
    if str(spec.path).lower().endswith(".json"):
        from ..io.coco import open_coco_dataset

        return open_coco_dataset(spec.path)
    from ..io.dataset import open_nocs_dataset

    return open_nocs_dataset(spec.path)


class MixedSources(torch.utils.data.Dataset):
    """Training samples by global index (any non-negative int) over the configured sources.

    Args:
        config: the training config (sources, seed, augmentation).
        input_channels: the model's input channels (4: depth goes in too).
        augment: apply the augmentation.
    """

    def __init__(self, config: TrainConfig, *, input_channels: int = 3, augment: bool = True):
        if not config.sources:
            raise NocsError("no training data: give at least one source (--camera / --real / --coco)")
        self.config = config
        self.input_channels = input_channels
        self.augment = augment
        self.datasets = [open_source(spec) for spec in config.sources]
        self.weights = source_weights(config.sources, [len(d) for d in self.datasets])
        self._cumulative = np.cumsum(self.weights)

    def __len__(self) -> int:  # nominal: indices are unbounded, the sampler decides
        return 2**62

    def locate(self, index: int, attempt: int = 0) -> tuple[int, int, np.random.Generator]:
        """(source, frame, augmentation generator) of sample ``index`` (draw ``attempt``)."""
        rng = np.random.default_rng([self.config.seed, int(index), attempt])
        source = int(np.searchsorted(self._cumulative, rng.random() * self._cumulative[-1], side="right"))
        source = min(source, len(self.datasets) - 1)
        return source, int(rng.integers(len(self.datasets[source]))), rng

    def __getitem__(self, index: int):
        for attempt in range(MAX_DRAWS):
            source, frame_index, rng = self.locate(index, attempt)
            frame = self.datasets[source].load_frame(frame_index)
            sample = frame_target(frame, use_nocs=self.config.sources[source].nocs,
                                  rng=rng if self.augment else None, config=self.config,
                                  input_channels=self.input_channels)
            if sample is not None:
                return sample
        raise NocsError(f"no labelled object in {MAX_DRAWS} frames drawn for sample {index}: "
                        "do the training sources have meta and mask files?")


class StepSampler(torch.utils.data.Sampler):
    """Global sample indices for steps ``start_step`` .. ``end_step`` of one DDP rank.

    Step s of rank r takes indices ``(s * world + r) * batch + k``, k < batch: disjoint across ranks.
    """

    def __init__(self, *, start_step: int, end_step: int, batch_size: int, rank: int = 0, world_size: int = 1):
        self.start_step, self.end_step = start_step, end_step
        self.batch_size, self.rank, self.world_size = batch_size, rank, world_size

    def __len__(self) -> int:
        return max(0, self.end_step - self.start_step) * self.batch_size

    def __iter__(self):
        for step in range(self.start_step, self.end_step):
            base = (step * self.world_size + self.rank) * self.batch_size
            yield from range(base, base + self.batch_size)


def collate_samples(batch):
    """A batch as (list of images, list of targets), the detection models' input."""
    return [b[0] for b in batch], [b[1] for b in batch]
