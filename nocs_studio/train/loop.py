"""The training loop: SGD over the staged schedule, logs, validation, checkpoints, resume and DDP.

One process trains on the CPU or a GPU; under ``torchrun`` every process (rank) trains a replica
with ``DistributedDataParallel`` (NCCL on GPUs, gloo on CPUs) on its own samples, and rank 0 alone
logs, validates and writes checkpoints. The batch size is per process.

Exact resume: the samples are a function of (seed, index) (``data``), the learning rate a function
of the step (``schedule``), and the checkpoint holds the optimizer and RNG states, so K steps +
``--resume`` + K steps give the weights of 2K uninterrupted steps (on the same device and thread
count: float reductions are not associative).
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from ..errors import NocsError
from .config import TrainConfig
from .curves import plot_learning_curve
from .data import MixedSources, StepSampler, collate_samples
from .init_weights import load_initial_weights
from .schedule import learning_rate, set_trainable, stage_at
from .state import CHECKPOINT_NAME, MODEL_NAME, export_model, load_training_checkpoint, restore_rng_states, save_training_checkpoint

LOG_NAME = "train_log.jsonl"
CURVE_NAME = "learning_curve.png"


@dataclass(frozen=True)
class TrainResult:
    """Where a run ended: steps done, the last logged loss, the files written."""

    step: int
    last_loss: float
    checkpoint: Path
    model: Path
    log: Path


@dataclass(frozen=True)
class _Dist:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def _init_distributed(device_kind: str) -> _Dist:
    """Join the process group ``torchrun`` describes in the environment (no-op for one process)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return _Dist()
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device_kind == "cuda" else "gloo")
    return _Dist(rank=dist.get_rank(), world_size=dist.get_world_size(), local_rank=int(os.environ.get("LOCAL_RANK", "0")))


def _device(device: torch.device, dist: _Dist) -> torch.device:
    """The run's device: ``device`` (resolved and checked by ``resolve_device``), a bare ``cuda`` on the
    local rank's GPU."""
    if device.type == "cuda" and device.index is None:
        device = torch.device("cuda", dist.local_rank)
        torch.cuda.set_device(device)
    return device


class _JsonlLog:
    """Append-only JSONL log of rank 0; on resume, entries after the resumed step are dropped."""

    def __init__(self, path: Path, *, keep_until_step: int | None):
        self.path = path
        if keep_until_step is not None and path.is_file():
            from ..io.atomic import atomic_write_text

            kept = [line for line in path.read_text().splitlines()
                    if line.strip() and json.loads(line).get("step", 0) <= keep_until_step]
            atomic_write_text(path, "".join(line + "\n" for line in kept))
        elif keep_until_step is None and path.exists():
            path.unlink()

    def write(self, entry: dict) -> None:
        with open(self.path, "a", encoding="utf-8") as handle:
            handle.write(json.dumps(entry) + "\n")


RESUMABLE_CHANGES = frozenset({"workers", "checkpoint_every", "log_every"})
"""Config fields a resumed run may change: they decide neither the samples nor the weights."""


def train(
    config: TrainConfig | None,
    out_dir: str | os.PathLike,
    *,
    resume: bool | str | os.PathLike = False,
    until_step: int | None = None,
    device: str = "auto",
    threads: int | None = None,
    progress: bool = True,
) -> TrainResult:
    """Train (or continue training) a NOCS R-CNN as ``config`` says, writing into ``out_dir``.

    Args:
        config: the run's config. On resume the checkpoint's own config continues; a config given
            then must agree with it (except ``RESUMABLE_CHANGES``), or the run is refused: a resume
            never silently drops what the caller asked for. None on resume: the checkpoint's.
        out_dir: receives ``checkpoint.pt`` (training state, every ``checkpoint_every`` steps and at
            the end), ``model.pt`` (weights only, at the end), ``train_log.jsonl`` and, with a
            validation set, ``learning_curve.png`` (redrawn after every validation).
        resume: True to continue from ``out_dir/checkpoint.pt``, or a checkpoint path.
        until_step: stop after this many steps in total (e.g. to train in chunks); default: the
            end of the schedule.
        device: ``auto`` (CUDA when available), ``cpu``, ``cuda``...
        threads: torch CPU threads (``torch.set_num_threads``); None keeps torch's default.
        progress: show a tqdm progress bar (rank 0).

    Raises:
        NocsError / DataError: bad data, checkpoint or arguments.
    """
    from ..model import build_model

    if threads is not None:
        if threads < 1:
            raise NocsError(f"--threads must be at least 1, got {threads}")
        torch.set_num_threads(threads)
    out = Path(out_dir)
    from ..pipeline import resolve_device

    resolved = resolve_device(device)  # an unknown or absent device is reported before any process group starts
    dist = _init_distributed(resolved.type)
    dev = _device(resolved, dist)

    state, init_counts = None, None
    if resume:
        path = out / CHECKPOINT_NAME if resume is True else Path(resume)
        state = load_training_checkpoint(path)
        if config is not None:
            asked, saved = config.to_dict(), state.config.to_dict()
            differ = sorted(k for k in asked.keys() | saved.keys()
                            if k not in RESUMABLE_CHANGES and asked.get(k) != saved.get(k))
            if differ:
                raise NocsError(f"{path}: --resume continues the run as its checkpoint was configured; the options "
                                f"given differ from it in {', '.join(differ)} (give the run's own options, or only "
                                "--resume; a new run needs another --out)")
        config = state.config
        if state.world_size != dist.world_size:
            raise NocsError(f"{path}: saved by {state.world_size} processes, resumed with {dist.world_size}: "
                            "the samples would differ; resume with the same process count")
        model = state.model
        start = state.step
    else:
        if config is None:
            raise NocsError("a new training run needs a config")
        torch.manual_seed(config.seed)  # the same initial weights on every rank
        model = build_model(config.preset, **config.model_overrides)
        init_counts = load_initial_weights(model, config.init_weights) if config.init_weights else None
        start = 0
    end = config.total_steps if until_step is None else min(int(until_step), config.total_steps)
    model.to(dev).train()
    optimizer = torch.optim.SGD(model.parameters(), lr=config.stages[0].lr, momentum=config.momentum,
                                weight_decay=config.weight_decay)
    if state is not None:
        optimizer.load_state_dict(state.optimizer_state)
        restore_rng_states(state.rng)
    data = MixedSources(config, input_channels=model.config.input_channels)
    loader = torch.utils.data.DataLoader(
        data, batch_size=config.batch_size, collate_fn=collate_samples, num_workers=config.workers,
        # its own generator: the default one would draw from the global RNG when iteration starts,
        # which an uninterrupted run does once and a resumed run again
        generator=torch.Generator().manual_seed(config.seed),
        sampler=StepSampler(start_step=start, end_step=end, batch_size=config.batch_size,
                            rank=dist.rank, world_size=dist.world_size),
    )
    validator = None
    if config.val and dist.main:
        from .validate import Validator

        validator = Validator(config.val, frames=config.val_frames, protocol=config.val_protocol)

    out.mkdir(parents=True, exist_ok=True)
    log = _JsonlLog(out / LOG_NAME, keep_until_step=start if state is not None else None) if dist.main else None
    if log is not None:
        log.write({"step": start, "event": "resume" if state is not None else "start", "config": config.to_dict(),
                   "world_size": dist.world_size, "device": str(dev), "threads": torch.get_num_threads(),
                   "init_weights": init_counts})

    from tqdm import tqdm

    bar = tqdm(total=end, initial=start, desc="train", unit="step", disable=not (progress and dist.main))
    stage_index, wrapped = None, model
    last_loss, window, tick = math.nan, [], time.perf_counter()
    step = start
    for images, targets in loader:
        if stage_at(config, step) != stage_index:  # a new stage: new trainable set (and DDP wrapper)
            stage_index = stage_at(config, step)
            set_trainable(model, config.stages[stage_index].layers)
            wrapped = _wrap(model, dist, dev)
        lr = learning_rate(config, step)
        for group in optimizer.param_groups:
            group["lr"] = lr
        images = [image.to(dev, non_blocking=True) for image in images]
        targets = [{k: v.to(dev, non_blocking=True) for k, v in t.items()} for t in targets]
        losses = wrapped(images, targets)
        loss = sum(losses.values())
        if not torch.isfinite(loss):
            raise NocsError(f"the loss became {loss.item()} at step {step + 1} (lr {lr:g}): lower the learning rate")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_([p for p in model.parameters() if p.requires_grad], config.grad_clip)
        optimizer.step()
        step += 1
        bar.update(1)
        window.append({k: v.item() for k, v in losses.items()} | {"loss": loss.item(), "grad_norm": grad_norm.item()})
        if dist.main and (step % config.log_every == 0 or step == end):
            entry = {key: sum(w[key] for w in window) / len(window) for key in window[0]}
            last_loss = entry["loss"]
            now = time.perf_counter()
            log.write({"step": step, "stage": stage_index, "lr": lr, **entry, "s_per_step": (now - tick) / len(window)})
            bar.set_postfix(loss=f"{last_loss:.3f}")
            window, tick = [], now
        elif not dist.main and step % config.log_every == 0:
            window = []
        if dist.main and (step % config.checkpoint_every == 0 or step == end):
            save_training_checkpoint(out / CHECKPOINT_NAME, model, optimizer, step=step, config=config,
                                     samples_drawn=step * config.batch_size * dist.world_size,
                                     world_size=dist.world_size)
        if validator is not None and ((config.val_every and step % config.val_every == 0) or step == end):
            metrics = validator(model)
            set_trainable(model, config.stages[stage_index].layers)  # frozen BatchNorms back to eval
            log.write({"step": step, "event": "val", "protocol": config.val_protocol, **metrics})
            plot_learning_curve(log.path, out / CURVE_NAME)
            bar.write(f"step {step}: " + ", ".join(f"{k} {v:.1f}" if v is not None else f"{k} -" for k, v in metrics.items()))
    bar.close()
    if dist.main and step == config.total_steps:
        export_model(out / MODEL_NAME, model, step=step, config=config)
    if dist.world_size > 1:
        torch.distributed.barrier()
    return TrainResult(step=step, last_loss=last_loss, checkpoint=out / CHECKPOINT_NAME, model=out / MODEL_NAME,
                       log=out / LOG_NAME)


def _wrap(model, dist: _Dist, device: torch.device):
    """The module the step calls: the model itself, or a DDP wrapper over its trainable parameters."""
    if dist.world_size <= 1:
        return model
    from torch.nn.parallel import DistributedDataParallel

    ids = [device.index] if device.type == "cuda" else None
    # Unused parameters exist: the NOCS head on masks-only (COCO) batches, heads without a positive RoI.
    return DistributedDataParallel(model, device_ids=ids, find_unused_parameters=True)
