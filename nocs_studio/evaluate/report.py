"""``EvalReport``: the AP curves of an evaluation, the reported metrics, a table, JSON and plots."""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..categories import CLASS_COLORS, CLASS_NAMES, OBJECT_CLASS_IDS
from ..errors import DataError
from ..io.atomic import atomic_write_bytes
from .grids import DEGREE_THRESHOLDS, IOU_THRESHOLDS, METRIC_INDEX, METRIC_KEYS, SHIFT_THRESHOLDS_CM


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array)
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class EvalReport:
    """Result of ``evaluate``: AP in percent per class over the full threshold grids.

    Rows of the curves follow ``class_ids`` (bottle, bowl, camera, can, laptop, mug). A class with
    no ground truth is absent: its curve rows are NaN, and ``metrics``/``to_dict`` give ``None``;
    means are over the present classes only.

    Attributes:
        protocol: the protocol used ("exact", "fixed" or "nocs2019").
        iou_ap: (6, 101) AP per class at each 3D IoU threshold (``iou_thresholds``).
        pose_ap: (6, 62, 32) AP per class at each (degree, shift) threshold pair.
        num_gt: (6,) ground-truth objects per class.
        num_pred: (6,) predictions per class.
        num_gt_pose: (6,) ground truths matched at IoU 0.1: the pose AP's ground-truth count.
        num_images: images evaluated (those with ground truth or predictions).
        images_without_poses: images left out because some GT object has a 2D box only.
        iou_thresholds: (101,) 0..1.
        degree_thresholds: (62,) 0..60 and 360.
        shift_thresholds_cm: (32,) 0..15 step 0.5 and 100.
        class_ids: the class id of each row.
    """

    protocol: str
    iou_ap: np.ndarray
    pose_ap: np.ndarray
    num_gt: np.ndarray
    num_pred: np.ndarray
    num_gt_pose: np.ndarray
    num_images: int
    images_without_poses: int = 0
    iou_thresholds: np.ndarray = field(default_factory=lambda: _frozen(IOU_THRESHOLDS))
    degree_thresholds: np.ndarray = field(default_factory=lambda: _frozen(DEGREE_THRESHOLDS))
    shift_thresholds_cm: np.ndarray = field(default_factory=lambda: _frozen(SHIFT_THRESHOLDS_CM))
    class_ids: tuple[int, ...] = OBJECT_CLASS_IDS

    def __post_init__(self) -> None:
        for name in ("iou_ap", "pose_ap", "num_gt", "num_pred", "num_gt_pose"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    @property
    def class_names(self) -> tuple[str, ...]:
        """Name of each row's class."""
        return tuple(CLASS_NAMES[c] for c in self.class_ids)

    @property
    def present(self) -> np.ndarray:
        """(6,) bool: classes with ground truth (the others are absent)."""
        return self.num_gt > 0

    @property
    def mean_iou_ap(self) -> np.ndarray:
        """(101,) mean IoU AP over the present classes (NaN if none is present)."""
        return self._mean(self.iou_ap)

    @property
    def mean_pose_ap(self) -> np.ndarray:
        """(62, 32) mean pose AP over the present classes (NaN if none is present)."""
        return self._mean(self.pose_ap)

    def _mean(self, curves: np.ndarray) -> np.ndarray:
        if not self.present.any():
            return np.full(curves.shape[1:], np.nan)
        return curves[self.present].mean(axis=0)

    def _metric_rows(self, key: str, curves_iou: np.ndarray, curves_pose: np.ndarray) -> np.ndarray:
        index = METRIC_INDEX[key]
        return curves_iou[..., index[0]] if len(index) == 1 else curves_pose[..., index[0], index[1]]

    def metrics(self) -> dict[str, dict[str, float | None]]:
        """``{class name or "mean": {metric key: AP percent or None if absent}}``."""
        out: dict[str, dict[str, float | None]] = {}
        for key in METRIC_KEYS:
            per_class = self._metric_rows(key, self.iou_ap, self.pose_ap)
            for name, value, present in zip(self.class_names, per_class, self.present):
                out.setdefault(name, {})[key] = float(value) if present else None
            mean = float(self._metric_rows(key, self.mean_iou_ap, self.mean_pose_ap))
            out.setdefault("mean", {})[key] = None if np.isnan(mean) else mean
        return out

    def to_dict(self) -> dict:
        """JSON-ready numbers: the metrics per class and mean, counts, and what the mean is over."""
        metrics = self.metrics()
        per_class = {}
        for i, name in enumerate(self.class_names):
            per_class[name] = {
                "absent": not bool(self.present[i]),
                "num_gt": int(self.num_gt[i]),
                "num_pred": int(self.num_pred[i]),
                "num_gt_pose": int(self.num_gt_pose[i]),
                **metrics[name],
            }
        return {
            "protocol": self.protocol,
            "num_images": int(self.num_images),
            "images_without_poses": int(self.images_without_poses),
            "metrics": list(METRIC_KEYS),
            "mean": metrics["mean"],
            "mean_over": [n for n, p in zip(self.class_names, self.present) if p],
            "per_class": per_class,
        }

    def format_table(self) -> str:
        """The metrics as a text table: classes as rows, metrics as columns, the mean last."""
        metrics = self.metrics()
        width = max(len(k) for k in METRIC_KEYS) + 1
        header = f"{'class':<8}{'#gt':>6}{'#pred':>7}" + "".join(f"{k:>{width}}" for k in METRIC_KEYS)

        def cells(values: dict[str, float | None]) -> str:
            return "".join(f"{'-' if v is None else f'{v:.1f}':>{width}}" for v in values.values())

        lines = [f"protocol {self.protocol}: {self.num_images} images, AP in percent", header]
        for i, name in enumerate(self.class_names):
            lines.append(f"{name:<8}{int(self.num_gt[i]):>6}{int(self.num_pred[i]):>7}" + cells(metrics[name]))
        lines.append(f"{'mean':<8}{int(self.num_gt.sum()):>6}{int(self.num_pred.sum()):>7}" + cells(metrics["mean"]))
        absent = [n for n, p in zip(self.class_names, self.present) if not p]
        if self.images_without_poses:
            lines.append(f"{self.images_without_poses} images with 2D-box-only ground truth left out (see the 2D table)")
        if absent:
            lines.append(
                f"- = no ground truth ({', '.join(absent)}); mean over the {int(self.present.sum())} "
                "classes present (the 2019 code averages all 6)"
            )
        return "\n".join(lines)

    def write_plots(self, out_dir: str | os.PathLike) -> list[Path]:
        """Write AP curves as PNG files (the paper's result figure), per class and mean.

        Files: ``ap_3d_iou.png`` (AP vs 3D IoU threshold), ``ap_rotation.png`` (vs rotation error,
        no translation limit), ``ap_translation.png`` (vs translation error, no rotation limit) and
        ``ap_curves.png`` with the three side by side. Each is written atomically.

        Returns:
            The paths written.
        """
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        out_dir = Path(out_dir)
        if out_dir.exists() and not out_dir.is_dir():
            raise DataError(out_dir, "exists and is not a folder (plots need a folder)")
        panels = self._plot_panels()

        def save(figure: Figure, name: str) -> Path:
            FigureCanvasAgg(figure)
            buffer = io.BytesIO()
            figure.savefig(buffer, format="png", dpi=100)
            path = out_dir / name
            atomic_write_bytes(path, buffer.getvalue())
            return path

        written = []
        for name, panel in panels.items():
            figure = Figure(figsize=(5, 4), layout="constrained")
            self._draw_panel(figure.add_subplot(), *panel)
            written.append(save(figure, f"{name}.png"))
        figure = Figure(figsize=(15, 4), layout="constrained")
        for ax, panel in zip(figure.subplots(1, len(panels)), panels.values()):
            self._draw_panel(ax, *panel)
        figure.suptitle(f"NOCS evaluation ({self.protocol})")
        written.append(save(figure, "ap_curves.png"))
        return written

    def _plot_panels(self) -> dict[str, tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
        """name -> (x label, x values, per-class curves (6, X), mean curve (X,))."""
        return {
            "ap_3d_iou": ("3D IoU threshold (%)", 100 * self.iou_thresholds, self.iou_ap, self.mean_iou_ap),
            # The last grid entries are "no limit" (360 deg, 100 cm): the other axis' limit here.
            "ap_rotation": (
                "rotation error threshold (degrees)",
                self.degree_thresholds[:-1],
                self.pose_ap[:, :-1, -1],
                self.mean_pose_ap[:-1, -1],
            ),
            "ap_translation": (
                "translation error threshold (cm)",
                self.shift_thresholds_cm[:-1],
                self.pose_ap[:, -1, :-1],
                self.mean_pose_ap[-1, :-1],
            ),
        }

    def _draw_panel(self, ax, x_label: str, x: np.ndarray, curves: np.ndarray, mean: np.ndarray) -> None:
        for class_id, name, curve, present in zip(self.class_ids, self.class_names, curves, self.present):
            if present:
                ax.plot(x, curve, color=np.array(CLASS_COLORS[class_id]) / 255.0, label=name)
        if self.present.any():
            ax.plot(x, mean, color="black", linestyle="--", linewidth=2, label="mean")
        ax.set_xlabel(x_label)
        ax.set_ylabel("AP (%)")
        ax.set_ylim(0, 100)
        ax.set_xlim(x[0], x[-1])
        ax.grid(alpha=0.3)
        if self.present.any():
            ax.legend(loc="lower left" if "IoU" in x_label else "lower right", fontsize=8)
