"""The inference pipeline: RGB-D frame -> NOCS R-CNN -> per-object NOCS maps -> fitted poses.

``Predictor.load(checkpoint)`` builds the network a checkpoint describes on the best device (CUDA
when available); ``predict(rgb, depth_m, intrinsics)`` runs it and lifts every detection's NOCS
map with the depth into a metric pose and size with ``fit_similarity`` (``fit_nocs_pose``, also
used on ground-truth masks and NOCS maps by ``nocs-studio predict --method oracle``).

torch is imported only by ``Predictor``, so that the fitting half stays cheap to import.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .detection import Detection, FitReport
from .errors import NocsError
from .geometry import FitError, Intrinsics, backproject, fit_similarity
from .runtime import one_blas_thread

SHIPPED_CHECKPOINT = Path(__file__).parent / "data" / "models" / "nocs_cpu.pt"
"""Where the package's trained ``cpu`` checkpoint lives once one ships (issue 4)."""


def default_checkpoint() -> Path | None:
    """The shipped ``cpu`` checkpoint, or None while the package has none."""
    return SHIPPED_CHECKPOINT if SHIPPED_CHECKPOINT.is_file() else None


PREDICTED_NOCS_FIT = {"scale_estimate": "inverse", "extents_from": "depth", "extent_percentile": 99.0}
"""``fit_similarity`` options for a network's NOCS maps (``Predictor``'s defaults). Its values are
noisy, which shrinks Umeyama's least-squares scale (the inverse fit's is unbiased), and pulled
towards the object's centre at its silhouette, where the box's extremes are, so the box comes
from the inlier depth points in the fitted object frame (their 99th percentile) instead of the
NOCS values. On the 60 validation frames with the shipped run-2 checkpoint (exact protocol):
Umeyama's scale and the NOCS values' 98th percentile 3D50 64.3, 3D75 5.6; the inverse scale and
their maximum 73.9, 11.4; the inverse scale and the depth extents 77.9, 30.2; rotations the same."""

MIN_FIT_POINTS = 8
"""Fewer mask pixels with depth than this are not fitted (a handful of pixels gives no pose)."""


def fit_nocs_pose(
    class_id: int,
    mask: np.ndarray,
    nocs_map: np.ndarray,
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    *,
    rng: np.random.Generator | int | None = 0,
    handle_visible: bool = True,
    fit_options: dict | None = None,
    offset: tuple[int, int] = (0, 0),
):
    """Fit one object's pose and size from its mask, NOCS map and the frame's depth.

    ``mask`` and ``nocs_map`` cover the whole image, or (with ``offset``) a window of it such as a
    detection's ``InstanceCrop``: only the window's pixels are read either way.

    Args:
        class_id: the object's class id.
        mask: (h, w) bool instance mask on the window (the whole (H, W) image by default).
        nocs_map: (h, w, 3) NOCS values in [0, 1] on the same window (only the mask's pixels are read).
        depth_m: (H, W) depth in metres of the whole image (0 = no measurement).
        intrinsics: the camera of the image.
        rng: the RANSAC's random generator or seed.
        handle_visible: recorded in the pose (mugs: whether the handle is seen).
        fit_options: extra keyword options of ``fit_similarity``.
        offset: (row, col) of the window's top-left pixel in the image.

    Returns:
        ``(pose or None, FitReport)``: a ``FitError`` becomes a None pose with the reason.
        ``FitReport.inlier_pixels`` are image (row, col) either way.

    Raises:
        ValueError: the window does not lie inside the depth map, or the NOCS map's shape differs.
    """
    start = time.perf_counter()
    mask = np.asarray(mask, dtype=bool)
    nocs_map = np.asarray(nocs_map)
    if nocs_map.shape[:2] != mask.shape:
        raise ValueError(f"nocs_map {nocs_map.shape} does not match the mask {mask.shape}")
    points, (rows, cols), (crop_rows, crop_cols) = _lift_window(depth_m, intrinsics, mask, offset)
    n = len(points)
    if n < MIN_FIT_POINTS:
        reason = f"only {n} mask pixels have depth (need {MIN_FIT_POINTS})"
        return None, FitReport(ok=False, reason=reason, num_points=n, time_s=time.perf_counter() - start)
    nocs = np.clip(nocs_map[crop_rows, crop_cols].astype(np.float64), 0.0, 1.0)
    try:
        fit = fit_similarity(nocs, points, rng=rng, **(fit_options or {}))
    except FitError as exc:
        return None, FitReport(ok=False, reason=str(exc), num_points=n, time_s=time.perf_counter() - start)
    inlier_pixels = np.stack([rows[fit.inliers], cols[fit.inliers]], axis=1).astype(np.int32)
    report = FitReport(
        ok=True,
        num_points=n,
        inlier_ratio=float(fit.inlier_ratio),
        rms_residual_m=float(fit.rms_residual_m),
        inlier_pixels=inlier_pixels,
        time_s=time.perf_counter() - start,
    )
    return fit.pose(int(class_id), handle_visible=handle_visible), report


def _lift_window(depth_m: np.ndarray, intrinsics: Intrinsics, mask: np.ndarray, offset: tuple[int, int]):
    """``backproject`` of the mask's pixels on a window of the depth map.

    Returns ``(points, (rows, cols), (window_rows, window_cols))``: the points and their image and
    window pixel indices. The points are computed from image coordinates exactly as
    ``backproject(depth_m, intrinsics, full_mask)`` does, so a crop fits as the full mask would.
    """
    depth_m = np.asarray(depth_m)
    row0, col0 = int(offset[0]), int(offset[1])
    h, w = mask.shape
    if row0 < 0 or col0 < 0 or row0 + h > depth_m.shape[0] or col0 + w > depth_m.shape[1]:
        raise ValueError(f"a {h}x{w} mask at {(row0, col0)} does not fit the {depth_m.shape} depth map")
    if (row0, col0, h, w) == (0, 0, *depth_m.shape):
        points, (rows, cols) = backproject(depth_m, intrinsics, mask)
        return points, (rows, cols), (rows, cols)
    window = depth_m[row0:row0 + h, col0:col0 + w]
    crop_rows, crop_cols = np.nonzero(mask & np.isfinite(window) & (window > 0))
    rows, cols = crop_rows + row0, crop_cols + col0
    z = window[crop_rows, crop_cols].astype(np.float64)
    x = (cols - intrinsics.cx) * z / intrinsics.fx
    y = (rows - intrinsics.cy) * z / intrinsics.fy
    return np.stack([x, y, z], axis=1), (rows, cols), (crop_rows, crop_cols)


def resolve_device(device: str = "auto"):
    """``"auto"`` -> CUDA when available, else CPU; any other torch device string, checked to exist here.

    Raises:
        NocsError: not a device name, or a device this machine does not have (one line saying which).
    """
    import torch

    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        resolved = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise NocsError(f"unknown torch device {device!r} (use auto, cpu, cuda or cuda:N)") from None
    if resolved.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise NocsError(f"device {device!r}: CUDA is not available on this machine (use --device cpu or auto)")
        if resolved.index is not None and resolved.index >= count:
            raise NocsError(f"device {device!r} does not exist: this machine has {count} CUDA device(s) "
                            f"(cuda:0..cuda:{count - 1})")
    elif resolved.type not in ("cpu", "mps", "xpu"):
        raise NocsError(f"device {device!r}: only cpu and cuda devices are supported")
    return resolved


class Predictor:
    """A NOCS R-CNN plus the pose fitter: frames in, ``Detection`` lists out.

    Args:
        model: a ``NocsRCNN`` (``nocs_studio.model.build_model``), moved to ``device`` here.
        device: ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda:1"``...
        batch_size: images per network call in ``predict_batch``.
        seed: RANSAC seed; every frame's fits start from it, so results do not depend on order.
        min_score: detections scoring lower are dropped inside the network, before its mask and
            NOCS heads and the fitting (0 keeps all the network returns, which is what the AP
            evaluation wants; a viewer may prefer 0.5).
        fit_options: keyword options of ``fit_similarity``, over ``PREDICTED_NOCS_FIT``.
        max_detections: if given, at most this many detections per image (the best-scoring),
            cut inside the network like ``min_score``: the same first detections and fits as
            without the cap, at the cost of only those.
    """

    def __init__(self, model, *, device: str = "auto", batch_size: int = 2, seed: int = 0,
                 min_score: float = 0.0, fit_options: dict | None = None, max_detections: int | None = None):
        if batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        if max_detections is not None and max_detections < 1:
            raise ValueError(f"max_detections must be at least 1, got {max_detections}")
        self.max_detections = max_detections
        self.min_score = float(min_score)
        self.device = resolve_device(device)
        self.model = model.to(self.device).eval()
        self.config = model.config
        self.batch_size = int(batch_size)
        self.seed = int(seed)
        self.fit_options = {**PREDICTED_NOCS_FIT, **(fit_options or {})}

    @classmethod
    def load(cls, checkpoint: str | os.PathLike, *, device: str = "auto", preset: str | None = None,
             **options) -> Predictor:
        """A predictor for a checkpoint file (``nocs_studio.model.save_checkpoint``).

        Args:
            checkpoint: the file.
            device: see the class.
            preset: if given, the preset the checkpoint must come from.
            **options: the class's other keyword options.

        Raises:
            DataError: the file is missing, corrupt, or from another preset.
        """
        from .model.checkpoint import load_checkpoint

        loaded = load_checkpoint(checkpoint, preset=preset, map_location="cpu")
        return cls(loaded.model, device=device, **options)

    def detect(self, rgbs: Sequence[np.ndarray], depths_m: Sequence[np.ndarray] | None = None):
        """The network alone on a batch: one ``ImagePrediction`` per image (no fitting).

        Detections scoring below ``min_score``, and those past the best ``max_detections``, are
        dropped inside the network, before its mask and NOCS heads run on them.
        """
        from .model.inference import predict as run_network

        return run_network(self.model, rgbs, depths_m, min_score=self.min_score, max_detections=self.max_detections)

    def fit(self, prediction, depth_m: np.ndarray, intrinsics: Intrinsics) -> list[Detection]:
        """Fit a pose to every detection of one ``ImagePrediction``."""
        rng = np.random.default_rng(self.seed)
        detections = []
        for k in range(len(prediction)):
            if prediction.scores[k] < self.min_score:
                continue
            class_id = int(prediction.class_ids[k])
            # No basis to predict a mug's handle visibility from the network: assume it is seen
            # (the conservative choice: the non-symmetric rotation error is the stricter one).
            crop = prediction.crops[k]
            pose, report = fit_nocs_pose(
                class_id, crop.mask, crop.nocs, depth_m, intrinsics, offset=crop.offset,
                rng=rng, handle_visible=True, fit_options=self.fit_options,
            )
            detections.append(Detection.from_crop(
                class_id, float(prediction.scores[k]), prediction.boxes_xyxy[k], crop, pose, report,
            ))
        return detections

    def predict(self, rgb: np.ndarray, depth_m: np.ndarray, intrinsics: Intrinsics) -> list[Detection]:
        """Detections of one RGB-D frame (``rgb`` (H, W, 3) uint8, ``depth_m`` (H, W) metres)."""
        return self.predict_batch([rgb], [depth_m], intrinsics)[0]

    def predict_batch(
        self,
        rgbs: Sequence[np.ndarray],
        depths_m: Sequence[np.ndarray],
        intrinsics: Intrinsics | Sequence[Intrinsics],
    ) -> list[list[Detection]]:
        """Detections of several frames; the network runs ``batch_size`` images at a time.

        Args:
            rgbs: (H, W, 3) uint8 images.
            depths_m: their (H, W) depth maps in metres.
            intrinsics: one camera for all frames, or one per frame.
        """
        rgbs, depths_m = list(rgbs), list(depths_m)
        if len(rgbs) != len(depths_m):
            raise ValueError(f"got {len(rgbs)} images but {len(depths_m)} depth maps")
        cameras = [intrinsics] * len(rgbs) if isinstance(intrinsics, Intrinsics) else list(intrinsics)
        if len(cameras) != len(rgbs):
            raise ValueError(f"got {len(rgbs)} images but {len(cameras)} intrinsics")
        for rgb, depth in zip(rgbs, depths_m):
            if np.shape(depth) != np.shape(rgb)[:2]:
                raise ValueError(f"depth {np.shape(depth)} does not match the image {np.shape(rgb)[:2]}")
        out: list[list[Detection]] = []
        # One BLAS limit around network and fits, not one per fit: each restore of OpenBLAS's
        # thread count sets its workers spinning for a while on the cores the next network call
        # needs (2 torch threads: 240 -> 160 ms a 640x480 frame, `nocs-studio bench infer`).
        with one_blas_thread():
            for start in range(0, len(rgbs), self.batch_size):
                chunk = slice(start, start + self.batch_size)
                predictions = self.detect(rgbs[chunk], depths_m[chunk])
                for prediction, depth, camera in zip(predictions, depths_m[chunk], cameras[chunk]):
                    out.append(self.fit(prediction, depth, camera))
        return out
