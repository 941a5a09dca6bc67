"""Accuracy of the engine on a simulated scan: tracking ATE and click-initialised boxes vs the truth.

Behind the figures in the issue's closing note and a future ``nocs-studio bench annotate``:
``python -c "from annotate.sim_eval import evaluate_sim_scan; print(evaluate_sim_scan())"``.
"""

from __future__ import annotations

import time

import numpy as np

from nocs_studio.geometry import CAMERA_INTRINSICS, Intrinsics, box_corners, transform_points

from .init_objects import init_box_from_click
from .reconstruct import reconstruct
from .sim_scan import simulate_tabletop_scan
from .tracking import absolute_trajectory_error


def evaluate_sim_scan(
    *, frames: int = 60, boxes: int = 5, seed: int = 0, intrinsics: Intrinsics = CAMERA_INTRINSICS
) -> dict:
    """Track a noisy simulated scan with its poses withheld, click each box top, compare to the truth.

    Returns:
        JSON-ready figures: ``ate_mm``, ``seconds`` (tracking and fusion), ``warnings``, and over
        the boxes the worst ``centre_mm``, ``yaw_deg`` (modulo the footprint's 90-degree symmetry),
        ``size_percent`` (extents compared sorted) and ``corner_mm`` (fitted corner to the nearest
        true corner), with the boxes' world frame aligned to the truth by the ATE alignment.
    """
    scan = simulate_tabletop_scan(frames=frames, boxes=boxes, intrinsics=intrinsics, noise=True,
                                  with_poses=False, seed=seed)
    start = time.perf_counter()
    result = reconstruct(scan.sequence)
    seconds = time.perf_counter() - start
    ate, alignment = absolute_trajectory_error(result.camera_to_world, scan.camera_to_world)
    centre, yaw, size, corner = [], [], [], []
    for box in scan.boxes:
        top = box.center + np.array([0.0, box.size_m[1] / 2, 0.0])
        click = transform_points(np.linalg.inv(alignment), top[None])[0]
        init = init_box_from_click(result.measured_points, click, result.plane, normals=result.measured_normals)
        pose = alignment @ init.world_pose
        centre.append(1000 * np.linalg.norm(pose[:3, 3] - box.center))
        cos = abs(pose[:3, 0] @ box.world_pose[:3, 0])
        sin = abs(pose[:3, 0] @ box.world_pose[:3, 2])
        yaw.append(np.degrees(np.arccos(min(1.0, max(cos, sin)))))
        truth = np.sort(box.size_m)
        size.append(100 * np.max(np.abs(np.sort(init.size_m) - truth) / truth))
        fitted = transform_points(pose, box_corners(init.size_m))
        true = transform_points(box.world_pose, box_corners(box.size_m))
        corner.append(1000 * np.linalg.norm(fitted[:, None] - true[None], axis=2).min(axis=1).max())
    return {
        "frames": frames,
        "image": f"{intrinsics.width}x{intrinsics.height}",
        "seed": seed,
        "ate_mm": round(ate * 1000, 3),
        "seconds": round(seconds, 1),
        "warnings": len(result.warnings),
        "centre_mm": round(float(max(centre)), 2),
        "yaw_deg": round(float(max(yaw)), 2),
        "size_percent": round(float(max(size)), 2),
        "corner_mm": round(float(max(corner)), 2),
    }
