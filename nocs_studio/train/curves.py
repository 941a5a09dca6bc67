"""The learning curve: validation mAP against training steps, read from the JSONL training log.

A run started from another run's weights (``--init-weights``) continues that run's curve: given
several logs, each one's steps count on from the last step of the one before, and a dashed line
marks where it starts. ``python -m nocs_studio.train.curves LOG [LOG ...] OUT.png`` draws them.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from .validate import VAL_METRICS


def _read_log(log_path: str | os.PathLike) -> tuple[dict[str, list[tuple[int, float]]], int]:
    """The validation curve of a training log and its last step, in one pass over the file."""
    curve: dict[str, list[tuple[int, float]]] = {key: [] for key in VAL_METRICS}
    last = 0
    for line in Path(log_path).read_text(encoding="utf-8").splitlines():
        if not line.strip():
            continue
        entry = json.loads(line)
        last = max(last, int(entry.get("step", 0)))
        if entry.get("event") == "val":
            for key in VAL_METRICS:
                if entry.get(key) is not None:
                    curve[key].append((int(entry["step"]), float(entry[key])))
    return curve, last


def read_validation_curve(log_path: str | os.PathLike) -> dict[str, list[tuple[int, float]]]:
    """``{metric: [(step, AP percent), ...]}`` from the ``event == "val"`` lines of a training log."""
    return _read_log(log_path)[0]


def chained_validation_curve(log_paths: Sequence[str | os.PathLike]) -> tuple[dict[str, list[tuple[int, float]]], list[int]]:
    """``read_validation_curve`` of runs that continue each other, and the step where each starts."""
    curve: dict[str, list[tuple[int, float]]] = {key: [] for key in VAL_METRICS}
    starts, offset = [], 0
    for log in log_paths:
        points_of, last = _read_log(log)
        for key, points in points_of.items():
            curve[key].extend((offset + step, value) for step, value in points)
        starts.append(offset)
        offset += last
    return curve, starts


def plot_learning_curve(log_paths: str | os.PathLike | Sequence[str | os.PathLike],
                        png_path: str | os.PathLike) -> Path:
    """Write the validation mAP curves of one training log, or of runs that continue each other
    (see the module docstring), as a PNG (atomically); returns its path."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from ..io.atomic import atomic_write_bytes

    logs = [log_paths] if isinstance(log_paths, (str, os.PathLike)) else list(log_paths)
    curve, starts = chained_validation_curve(logs)
    figure = Figure(figsize=(6, 4), dpi=100)
    ax = figure.add_subplot()
    for key, points in curve.items():
        if points:
            steps, values = zip(*points)
            ax.plot(steps, values, marker="o", markersize=3, label=key)
    for start in starts[1:]:
        ax.axvline(start, color="grey", linestyle="--", linewidth=1)
    ax.set_xlabel("training step")
    ax.set_ylabel("validation mAP (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    ax.set_title("learning curve" if len(logs) == 1 else f"learning curve ({len(logs)} runs, each from the last one's weights)")
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", bbox_inches="tight")
    atomic_write_bytes(png_path, buffer.getvalue())
    return Path(png_path)


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit("usage: python -m nocs_studio.train.curves LOG [LOG ...] OUT.png")
    print(plot_learning_curve(sys.argv[1:-1], sys.argv[-1]))
