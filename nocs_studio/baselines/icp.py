"""The paper's ICP baseline: register the masked depth to a random model of the detected category.

What it does, per detection (the mask comes from the detector, the NOCS map is not used):

1. Back-project the mask pixels with depth to a camera-frame cloud.
2. Draw a random model of the category (a train instance of the CAMERA engine's procedural
   shapes, ``nocs_studio.synth.shapes.make_shape``) and sample its surface (NOCS - 0.5 units, so
   the model's box diagonal is 1).
3. Initialise the cloud -> model similarity at the cloud's centroid: the centroid goes to the model
   centre, the scale is 1 / (diagonal of the cloud's 5-95 percentile box), and the rotation is the
   upright object facing the camera (object y up = camera -y, object +z towards the camera).
4. Run open3d's point-to-point ICP, first rigid at the initial scale, then with scale estimation
   (``with_scaling=True``, half the correspondence distance), from the cloud to the model (the partial view is the source, so every observed point seeks its nearest model
   point; the other direction would pull the unseen back of the model onto the front surface).
5. Invert the result into the NOCS pose convention: ``p_cam = s R (p_nocs - 0.5) + t``; the box
   extents are the drawn model's.

open3d is imported only here.
"""

from __future__ import annotations

import time

import numpy as np

from ..detection import Detection, FitReport
from ..geometry import Intrinsics, ObjectPose, backproject

MIN_POINTS = 8
"""Fewer mask pixels with depth than this are not registered."""

UPRIGHT_FACING_CAMERA = np.diag([1.0, -1.0, -1.0])
"""Camera -> object rotation of an upright object facing the camera (its own inverse)."""


def _model_points(class_id: int, rng: np.random.Generator, count: int, instance_id: int | None):
    import trimesh

    from ..synth.shapes import make_shape, nth_instance_id

    if instance_id is None:  # a random train model of the category, as in the paper
        instance_id = nth_instance_id("train", int(rng.integers(0, 64)))
    shape = make_shape(class_id, instance_id)
    points, _ = trimesh.sample.sample_surface(shape.mesh, count, seed=int(rng.integers(2**31)))
    return np.asarray(points, dtype=np.float64), np.asarray(shape.extents, dtype=np.float64)


def icp_pose(
    class_id: int,
    mask: np.ndarray,
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    *,
    rng: np.random.Generator | int | None = 0,
    model_points: int = 2000,
    max_cloud_points: int = 4000,
    max_correspondence: float = 0.15,
    max_iterations: int = 50,
    instance_id: int | None = None,
) -> tuple[ObjectPose | None, FitReport]:
    """The ICP baseline's pose for one mask (see the module docstring).

    Args:
        class_id: the detected class (picks the model family).
        mask: (H, W) bool mask.
        depth_m: (H, W) depth in metres.
        intrinsics: the camera.
        rng: draws the model, its surface samples and the cloud subsample.
        model_points: surface samples of the model.
        max_cloud_points: the cloud is subsampled to at most this many points.
        max_correspondence: ICP correspondence distance, in model (NOCS) units.
        max_iterations: ICP iterations.
        instance_id: register to this CAMERA-engine model of the class instead of a random one.

    Returns:
        ``(pose or None, FitReport)``; ``inlier_ratio`` is ICP's fitness (the fraction of the cloud
        with a model point within ``max_correspondence``), ``rms_residual_m`` its inlier RMSE.
    """
    import open3d as o3d

    start = time.perf_counter()
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(0 if rng is None else rng)
    cloud, (rows, cols) = backproject(depth_m, intrinsics, mask)
    n = len(cloud)
    if n < MIN_POINTS:
        reason = f"only {n} mask pixels have depth (need {MIN_POINTS})"
        return None, FitReport(ok=False, reason=reason, num_points=n, time_s=time.perf_counter() - start)
    keep = np.sort(gen.choice(n, max_cloud_points, replace=False)) if n > max_cloud_points else np.arange(n)
    cloud, rows, cols = cloud[keep], rows[keep], cols[keep]
    model, extents = _model_points(class_id, gen, model_points, instance_id)

    lo, hi = np.percentile(cloud, [5, 95], axis=0)
    size = float(np.linalg.norm(hi - lo))
    if not size > 0:
        return None, FitReport(ok=False, reason="the masked depth points coincide", num_points=n,
                               time_s=time.perf_counter() - start)
    init = np.eye(4)
    init[:3, :3] = UPRIGHT_FACING_CAMERA / size
    init[:3, 3] = -init[:3, :3] @ cloud.mean(axis=0)

    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model))
    registration = o3d.pipelines.registration
    criteria = registration.ICPConvergenceCriteria(max_iteration=max_iterations)
    # Rigid first, at the initial scale: scaled ICP from a poor start shrinks the cloud into the
    # model (every point then has a close neighbour), so scale is freed only once it is aligned.
    rigid = registration.registration_icp(
        source, target, max_correspondence, init, registration.TransformationEstimationPointToPoint(), criteria
    )
    result = registration.registration_icp(
        source, target, max_correspondence / 2, rigid.transformation,
        registration.TransformationEstimationPointToPoint(with_scaling=True), criteria,
    )
    transform = np.asarray(result.transformation)
    det = float(np.linalg.det(transform[:3, :3]))
    if not det > 0 or not np.isfinite(transform).all():
        return None, FitReport(ok=False, reason="ICP diverged (no positive similarity)", num_points=n,
                               time_s=time.perf_counter() - start)
    s_inv = float(np.cbrt(det))  # cloud (metres) -> model (NOCS units)
    rotation_inv = transform[:3, :3] / s_inv
    scale = 1.0 / s_inv
    rotation = rotation_inv.T
    translation = -scale * rotation @ transform[:3, 3]
    matched = np.asarray(result.correspondence_set, dtype=np.int64).reshape(-1, 2)[:, 0]
    report = FitReport(
        ok=True,
        num_points=n,
        inlier_ratio=float(result.fitness),
        rms_residual_m=float(result.inlier_rmse) * scale,
        inlier_pixels=np.stack([rows[matched], cols[matched]], axis=1).astype(np.int32),
        time_s=time.perf_counter() - start,
    )
    return ObjectPose(class_id, rotation, translation, scale, extents), report


class IcpBaseline:
    """Detections from a ``Predictor``'s network, poses from ``icp_pose`` instead of the NOCS maps.

    Args:
        predictor: a ``nocs_studio.pipeline.Predictor`` (only its network is used).
        seed: seeds each frame's model draws, so results do not depend on the order of frames.
        icp_options: extra keyword options of ``icp_pose``.
    """

    def __init__(self, predictor, *, seed: int = 0, icp_options: dict | None = None):
        self.predictor = predictor
        self.seed = int(seed)
        self.icp_options = dict(icp_options or {})

    def predict(self, rgb: np.ndarray, depth_m: np.ndarray, intrinsics: Intrinsics) -> list[Detection]:
        """Detections of one frame with ICP poses."""
        (prediction,) = self.predictor.detect([rgb], [depth_m])
        rng = np.random.default_rng(self.seed)
        detections = []
        for k in range(len(prediction)):
            class_id = int(prediction.class_ids[k])
            pose, report = icp_pose(class_id, prediction.masks[k], depth_m, intrinsics, rng=rng, **self.icp_options)
            detections.append(Detection(
                class_id=class_id, score=float(prediction.scores[k]), box_xyxy=prediction.boxes_xyxy[k],
                mask=prediction.masks[k], nocs_map=prediction.nocs[k], pose=pose, fit=report,
            ))
        return detections
