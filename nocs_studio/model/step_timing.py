"""Time a training step and an inference step of a preset on synthetic images (prints JSON).

``python -m nocs_studio.model.step_timing --preset cpu --size 320x240 --batch 4`` builds the
preset with random weights, makes a batch of images with a few rectangles (boxes, masks, NOCS
maps), and reports the median wall time of SGD training steps and of single-image inference,
with the machine's thread count and load so that figures from busy machines can be recognised.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time


def _batch(batch: int, width: int, height: int, generator):
    import torch

    images, targets = [], []
    for _ in range(batch):
        images.append(torch.rand((3, height, width), generator=generator))
        boxes, masks = [], []
        for k in range(3):
            x1, y1 = int(width * (0.1 + 0.28 * k)), int(height * (0.2 + 0.15 * k))
            x2, y2 = x1 + width // 5, y1 + height // 4
            mask = torch.zeros((height, width), dtype=torch.uint8)
            mask[y1:y2, x1:x2] = 1
            boxes.append([x1, y1, x2, y2])
            masks.append(mask)
        masks = torch.stack(masks)
        targets.append({
            "boxes": torch.tensor(boxes, dtype=torch.float32),
            "labels": torch.tensor([1, 3, 6]),
            "masks": masks,
            "nocs": torch.rand((3, height, width), generator=generator) * masks.amax(0),
        })
    return images, targets


def measure(*, preset: str, width: int, height: int, batch: int, repeat: int, threads: int | None) -> dict:
    """Median seconds of a train step (batch images) and of an inference step (one image)."""
    import torch

    from .nocs_rcnn import build_model

    if threads:
        torch.set_num_threads(threads)
    generator = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    model = build_model(preset)
    images, targets = _batch(batch, width, height, generator)
    optimizer = torch.optim.SGD(model.parameters(), lr=1e-3, momentum=0.9, weight_decay=1e-4)

    def train_step():
        losses = model(images, targets)
        optimizer.zero_grad()
        sum(losses.values()).backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        optimizer.step()

    train = _median_seconds(train_step, repeat=repeat)
    model.eval()
    with torch.inference_mode():
        infer = _median_seconds(lambda: model(images[:1]), repeat=repeat)
    return {
        "preset": preset,
        "input": f"{width}x{height}",
        "network_input": f"{model.config.max_size}x{model.config.min_size} (model resize)",
        "train_batch": batch,
        "train_step_s": round(train, 4),
        "inference_step_s": round(infer, 4),
        "parameters_m": round(sum(p.numel() for p in model.parameters()) / 1e6, 2),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "platform": platform.platform(),
    }


def _median_seconds(fn, *, repeat: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--size", default="320x240", help="input WIDTHxHEIGHT (default 320x240)")
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    print(json.dumps(measure(preset=args.preset, width=width, height=height, batch=args.batch,
                             repeat=args.repeat, threads=args.threads), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
