"""The mAP of the frames seen so far: their GT and detections as ``ImageResult``s, scored by
``nocs_studio.evaluate`` (the viewer does no evaluation of its own), and the AP curves as plotly.
"""

from __future__ import annotations

import numpy as np

from nocs_studio.categories import CLASS_COLORS
from nocs_studio.evaluate import METRIC_KEYS, EvalReport, evaluate
from nocs_studio.io.results import ImageResult

from .frame_cache import PreparedFrame


def _mask_box_yxyx(mask: np.ndarray | None) -> list[int]:
    if mask is None or not mask.any():
        return [0, 0, 0, 0]
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return [int(rows[0]), int(cols[0]), int(rows[-1]) + 1, int(cols[-1]) + 1]


def image_result(prepared: PreparedFrame) -> ImageResult | None:
    """The frame's GT and detections as an ``ImageResult``; None when it has no detections to score.

    A frame without a prediction source entry (no results pickle, model not run yet) is not an
    image of the evaluation; a frame with detections but no GT counts (its detections are false
    positives), as ``nocs-studio eval`` counts it.
    """
    if prepared.predictions is None:
        return None
    objects = prepared.predictions.objects
    gt = prepared.gt
    num_gt = 0 if gt is None else len(gt)
    return ImageResult(
        source="",
        image_id=prepared.index,
        image_path=prepared.frame_id,
        gt_class_ids=np.asarray(gt.class_ids if num_gt else np.zeros(0), dtype=np.int64),
        gt_rts=np.asarray(gt.rts if num_gt else np.zeros((0, 4, 4)), dtype=np.float64),
        gt_scales=np.asarray(gt.scales if num_gt else np.zeros((0, 3)), dtype=np.float64),
        gt_handle_visibility=np.asarray(gt.handle_visibility if num_gt else np.zeros(0), dtype=np.int64),
        gt_bboxes=np.asarray(gt.bboxes if num_gt else np.zeros((0, 4)), dtype=np.int64).reshape(-1, 4),
        pred_class_ids=np.array([o.class_id for o in objects], dtype=np.int64),
        pred_bboxes=np.array([_mask_box_yxyx(o.mask) for o in objects], dtype=np.int64).reshape(-1, 4),
        pred_scores=np.array([o.score for o in objects], dtype=np.float64),
        pred_rts=np.array([o.rt for o in objects], dtype=np.float64).reshape(-1, 4, 4),
        pred_scales=np.array([o.extents for o in objects], dtype=np.float64).reshape(-1, 3),
    )


def evaluate_seen(results: dict[int, ImageResult], *, protocol: str) -> EvalReport | None:
    """``evaluate`` over the seen frames' results in frame order (None when there is none)."""
    if not results:
        return None
    return evaluate([results[i] for i in sorted(results)], protocol=protocol)


def metrics_markdown(report: EvalReport | None, *, frames_seen: int) -> str:
    """The 8 reported metrics (mean over the classes with GT) as a markdown table."""
    if report is None:
        return "No frame with detections seen yet."
    mean = report.metrics()["mean"]
    present = ", ".join(n for n, p in zip(report.class_names, report.present) if p) or "none"
    cells = " | ".join("-" if mean[k] is None else f"{mean[k]:.1f}" for k in METRIC_KEYS)
    return (f"mAP (%) over **{report.num_images}** images of {frames_seen} frames seen, protocol "
            f"`{report.protocol}`; classes with GT: {present}\n\n"
            f"| {' | '.join(METRIC_KEYS)} |\n|{'---|' * len(METRIC_KEYS)}\n| {cells} |")


def ap_figure(report: EvalReport):
    """A plotly figure: AP vs 3D IoU, vs rotation and vs translation threshold, per class and mean."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    # The curves of ``nocs-studio eval --plots``; the grids' last entries (360 deg, 100 cm) are
    # "no limit", the other axis' setting in the rotation and translation panels.
    panels = (
        (100 * report.iou_thresholds, report.iou_ap, report.mean_iou_ap),
        (report.degree_thresholds[:-1], report.pose_ap[:, :-1, -1], report.mean_pose_ap[:-1, -1]),
        (report.shift_thresholds_cm[:-1], report.pose_ap[:, -1, :-1], report.mean_pose_ap[-1, :-1]),
    )
    figure = make_subplots(rows=3, cols=1, vertical_spacing=0.09,
                           subplot_titles=("AP vs 3D IoU (%)", "AP vs rotation (deg)", "AP vs translation (cm)"))
    for row, (x, curves, mean) in enumerate(panels, start=1):
        for class_id, name, curve, present in zip(report.class_ids, report.class_names, curves, report.present):
            if present:
                figure.add_trace(go.Scatter(x=x, y=curve, name=name, legendgroup=name, showlegend=row == 1,
                                            line={"color": "rgb({},{},{})".format(*CLASS_COLORS[class_id])}), row=row, col=1)
        if report.present.any():
            figure.add_trace(go.Scatter(x=x, y=mean, name="mean", legendgroup="mean", showlegend=row == 1,
                                        line={"color": "black", "dash": "dash", "width": 2}), row=row, col=1)
        figure.update_yaxes(range=[0, 101], row=row, col=1)
    figure.update_layout(margin={"l": 30, "r": 10, "t": 30, "b": 20}, height=620,
                         legend={"orientation": "h", "y": -0.05}, font={"size": 10})
    return figure
