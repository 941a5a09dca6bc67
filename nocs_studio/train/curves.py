"""The learning curve: validation mAP against training steps, read from the JSONL training log."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .validate import VAL_METRICS


def read_validation_curve(log_path: str | os.PathLike) -> dict[str, list[tuple[int, float]]]:
    """``{metric: [(step, AP percent), ...]}`` from the ``event == "val"`` lines of a training log."""
    curve: dict[str, list[tuple[int, float]]] = {key: [] for key in VAL_METRICS}
    for line in Path(log_path).read_text(encoding="utf-8").splitlines():
        if not line.strip():
            continue
        entry = json.loads(line)
        if entry.get("event") == "val":
            for key in VAL_METRICS:
                if entry.get(key) is not None:
                    curve[key].append((int(entry["step"]), float(entry[key])))
    return curve


def plot_learning_curve(log_path: str | os.PathLike, png_path: str | os.PathLike) -> Path:
    """Write the validation mAP curves of a training log as a PNG (atomically); returns its path."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from ..io.atomic import atomic_write_bytes

    curve = read_validation_curve(log_path)
    figure = Figure(figsize=(6, 4), dpi=100)
    ax = figure.add_subplot()
    for key, points in curve.items():
        if points:
            steps, values = zip(*points)
            ax.plot(steps, values, marker="o", markersize=3, label=key)
    ax.set_xlabel("training step")
    ax.set_ylabel("validation mAP (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    ax.set_title("learning curve")
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", bbox_inches="tight")
    atomic_write_bytes(png_path, buffer.getvalue())
    return Path(png_path)
