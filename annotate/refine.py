"""Refinement of an initialised object: ICP of its model against the fused scene, and its size.

The object's scene points (``Reconstruction.measured_points`` inside its grown box, above the
table) are registered to the model (point-to-plane ICP, open3d, the model's exact normals as the
target's): the scene sees only part of the object, so the partial cloud goes to the whole model,
not the other way round. The click box gives the yaw only modulo the footprint's symmetry, so for a
class with a front (mug, camera, laptop) ICP starts from ``yaw_hypotheses`` yaws about the box's
vertical axis, the box's own first, and the best fit (the lowest truncated quadratic cost, see
``RefineSettings.select_distance_m``) wins. A mug's click box already points at its handle when the handle is seen
(``init_objects.handle_direction``): the other starts all reach about the same share of points
(the round body fits at any yaw), so the box's yaw is what makes the choice safe.

Size: a scan knows its size. A template is re-sized from the refined points: along x and z the
scene points and their closest template points are related by a least-squares scale and offset
per axis (for a class symmetric about y: the points' radius about the axis instead), the height is the top's height above the support plane (the object stands on it), and
ICP and the re-sizing alternate a few times. A mug is re-sized by
part (``_resize_mug``): its body's diameter and its handle's reach, since the template's ratio
of the two is not the instance's (measured: 12.6% short along x on a generated mug before). The template's profile is not the object's, which
limits this (measured: a bottle's diameter along its less-seen axis 5-9% small, its shoulders
pulling the fit inwards; a round class takes the larger of its two; the points' radius about the
axis fixes bottles but edge pixels push it outwards on cans, by up to 18%).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nocs_studio.categories import MUG, is_symmetric
from nocs_studio.geometry import make_transform, rotation_about_y, transform_points

from .object_model import ObjectModel, category_template
from .support_plane import SupportPlane


@dataclass(frozen=True)
class RefineSettings:
    """Parameters of the refinement.

    Attributes:
        margin_m: the box is grown by this much to gather the object's scene points.
        table_clearance_m: points lower than this above the support plane belong to the table.
        distances_m: ICP correspondence distances, one ICP run each, coarse to fine.
        model_points: points sampled on the model (the ICP target).
        resize_rounds: ICP / re-size alternations for a template.
        max_resize_step: a re-size round changes an extent by at most this factor.
        select_distance_m: the best start has the lowest truncated quadratic cost at this distance
            (a scene point costs its squared distance to the model, at most this distance squared).
            Measured on a generated mug and its scan: the former key (the share of points within
            it, then within the finest distance, both rounded) took a start 1.5 deg off over one
            0.4 deg off on 3 of 18 runs.
        top_percentile: an upright template's height is this percentile of its points' heights.
        yaw_hypotheses: starting yaws (evenly spaced about the box's vertical) for a class with a front.
        upright_template: a template's pose is kept upright on the support plane (y along its
            normal, its bottom on it): a template's profile differs from the object's, and the
            free fit slides along the mismatch (measured: 2 cm on a bottle), while the contact
            with the table is exact.
        round_template_distance_m: the finest ICP distance for the template of a class symmetric
            about y: its profile is not the object's, and finer than this only the heights where
            the two agree are inliers, on whichever side those are seen, and the fit slides there
            (measured on 12 reconstructions of a generated scan, worst centre error at 3 / 5 mm:
            bowl 7.1 / 3.3 mm, bottle 2.16 / 1.79 mm, can 1.57 / 1.65 mm).
    """

    margin_m: float = 0.02
    table_clearance_m: float = 0.004
    distances_m: tuple[float, ...] = (0.02, 0.01, 0.005, 0.003)
    model_points: int = 20000
    resize_rounds: int = 4
    max_resize_step: float = 1.25
    yaw_hypotheses: int = 8
    select_distance_m: float = 0.01
    top_percentile: float = 99.0
    upright_template: bool = True
    round_template_distance_m: float = 0.005


@dataclass(frozen=True)
class Refinement:
    """A refined object.

    Attributes:
        world_pose: 4x4 rigid object-to-world transform (box centre, canonical axes).
        size_m: (3,) metric box extents.
        model: the model it was fitted with (a template re-sized to ``size_m``).
        fitness: share of the object's scene points within the finest ICP distance of the model.
        rmse_m: their RMS distance to the model.
        point_count: scene points used.
        warnings: from loading the model, and about a weak fit.
    """

    world_pose: np.ndarray
    size_m: np.ndarray
    model: ObjectModel
    fitness: float
    rmse_m: float
    point_count: int
    warnings: tuple[str, ...]


def object_points(points: np.ndarray, world_pose: np.ndarray, size_m: np.ndarray, plane: SupportPlane | None,
                  *, settings: RefineSettings = RefineSettings()) -> np.ndarray:
    """Indices of the scene points inside the object's box grown by ``margin_m``, above the table."""
    local = transform_points(np.linalg.inv(world_pose), points)
    inside = np.all(np.abs(local) <= np.asarray(size_m) / 2 + settings.margin_m, axis=1)
    if plane is not None:
        inside &= plane.height(points) > settings.table_clearance_m
    return np.flatnonzero(inside)


def _model_cloud(model: ObjectModel, count: int):
    """``count`` points sampled on the model (with its face normals), and the part index of each.

    Drawn with a fixed seed (open3d's sampler draws from its global generator), so that a run's
    outcome does not hang on the draw (on one captured mug scan, one seed in three gave a wrong yaw).
    open3d's ICP itself still varies in the last digits from run to run (about 1 mm on a bowl
    template, also with one thread).
    """
    import open3d as o3d
    import trimesh

    mesh = trimesh.Trimesh(model.metric_vertices(), model.faces, process=False)
    samples, faces = trimesh.sample.sample_surface(mesh, count, seed=0)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(samples))
    cloud.normals = o3d.utility.Vector3dVector(mesh.face_normals[faces])
    return cloud, np.asarray(model.shape.face_parts)[faces].astype(np.int64)


def _icp(source, target, world_pose: np.ndarray, distances: tuple[float, ...]) -> tuple[np.ndarray, float, float]:
    """Point-to-plane ICP of scene points (world) to the model (object frame); returns the new world pose."""
    import open3d as o3d

    estimation = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    criteria = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=40)
    world_to_object = np.linalg.inv(world_pose)
    result = None
    for distance in distances:
        result = o3d.pipelines.registration.registration_icp(source, target, distance, world_to_object,
                                                             estimation, criteria)
        world_to_object = np.asarray(result.transformation)
    return np.linalg.inv(world_to_object), float(result.fitness), float(result.inlier_rmse)


def _evaluate(source, target, world_pose: np.ndarray, distance: float) -> tuple[float, float]:
    """(fitness, inlier RMSE) of the scene points against the model at ``world_pose``."""
    import open3d as o3d

    result = o3d.pipelines.registration.evaluate_registration(source, target, distance, np.linalg.inv(world_pose))
    return float(result.fitness), float(result.inlier_rmse)


def _resize(local: np.ndarray, model_points: np.ndarray, size_m: np.ndarray, *, distance_m: float,
            max_step: float) -> np.ndarray:
    """New extents from points in the object frame and their closest model points (least squares per axis)."""
    from scipy.spatial import cKDTree

    gap, nearest = cKDTree(model_points).query(local, distance_upper_bound=distance_m)
    close = np.isfinite(gap)
    if close.sum() < 30:
        return size_m
    p, q = local[close], model_points[nearest[close]]
    new = np.array(size_m, dtype=np.float64)
    for axis in range(3):
        qa = q[:, axis] - q[:, axis].mean()
        spread = float(qa @ qa)
        if spread < len(qa) * (0.1 * size_m[axis]) ** 2:  # the points do not span this axis
            continue
        factor = float(qa @ (p[:, axis] - p[:, axis].mean())) / spread
        new[axis] *= np.clip(factor, 1 / max_step, max_step)
    return new


def _resize_mug(local: np.ndarray, model: ObjectModel, model_points: np.ndarray, model_parts: np.ndarray,
                size_m: np.ndarray, *, distance_m: float, max_step: float) -> np.ndarray:
    """New extents of a mug: its body's diameter and its handle's reach, each from its own points.

    The template is fitted part by part (``object_model._stretch_mug``: the body's diameter is the
    box's z extent, the handle reaches out over the rest of its x extent), so the two are measured
    apart: the body's points give one scale for both horizontal axes (it is round; the least-squares
    scale of x and z pooled), the points near the handle the scale of its reach along +x from
    the body's side. Without enough handle points (the handle unseen) the reach keeps its ratio to
    the body.
    """
    from scipy.spatial import cKDTree

    size = np.asarray(size_m, dtype=np.float64)
    if "handle" not in model.shape.part_names:
        return _resize(local, model_points, size, distance_m=distance_m, max_step=max_step)
    on_handle = model_parts == model.shape.part_names.index("handle")
    gap, nearest = cKDTree(model_points).query(local, distance_upper_bound=distance_m)
    close = np.isfinite(gap)
    if close.sum() < 30:
        return size
    p, q = local[close], model_points[nearest[close]]
    handle = on_handle[nearest[close]]

    def scale(qa: np.ndarray, pa: np.ndarray) -> float:
        qa, pa = qa - qa.mean(axis=0), pa - pa.mean(axis=0)
        return float(np.clip(np.sum(qa * pa) / max(float(np.sum(qa * qa)), 1e-12), 1 / max_step, max_step))

    vertices = model.metric_vertices()
    body_right = float(model_points[~on_handle, 0].max())
    reach = float(vertices[:, 0].max()) - body_right
    body = ~handle
    diameter = size[2] * (scale(q[body][:, [0, 2]], p[body][:, [0, 2]]) if body.sum() >= 30 else 1.0)
    ratio = diameter / size[2]
    # the handle's points beyond the body's side: their spread along x against the template's
    out = handle & (q[:, 0] > body_right)
    if out.sum() >= 15 and np.ptp(q[out, 0]) > 0.3 * reach:
        reach *= scale(q[out, 0], p[out, 0])
    else:
        reach *= ratio
    return np.array([diameter + reach, size[1], diameter])


def _yaw_hypotheses(world_pose: np.ndarray, size_m: np.ndarray, class_id: int, count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Starting (pose, size) pairs: the box as given, and for a class with a front ``count`` yaws about its vertical.

    A yaw near a quarter turn swaps the box's horizontal extents (the box's x runs along the
    footprint's longer side, which need not be the object's x).
    """
    size = np.asarray(size_m, dtype=np.float64)
    if is_symmetric(class_id):
        return [(world_pose, size)]
    out = []
    for k in range(count):
        yaw = 2 * np.pi * k / count
        pose = world_pose @ make_transform(rotation_about_y(yaw), np.zeros(3))
        swapped = abs(np.sin(yaw)) > abs(np.cos(yaw)) + 1e-9
        out.append((pose, size[[2, 1, 0]] if swapped else size.copy()))
    return out


def stand_upright(world_pose: np.ndarray, size_m: np.ndarray, plane: SupportPlane) -> np.ndarray:
    """The pose turned to y along the plane normal (keeping its yaw) and moved to stand on the plane."""
    up = plane.normal
    x = world_pose[:3, 0] - (world_pose[:3, 0] @ up) * up
    x /= np.linalg.norm(x)
    rotation = np.stack([x, up, np.cross(x, up)], axis=1)
    centre = world_pose[:3, 3] - (plane.height(world_pose[:3, 3][None])[0] - size_m[1] / 2) * up
    return make_transform(rotation, centre)


def refine_object(
    points: np.ndarray,
    *,
    world_pose: np.ndarray,
    size_m: np.ndarray,
    class_id: int,
    model: ObjectModel | None = None,
    plane: SupportPlane | None = None,
    settings: RefineSettings = RefineSettings(),
) -> Refinement:
    """Refine an object's pose (and, without a scan, its size) against the scene points.

    Args:
        points: (N, 3) scene points, world frame (``Reconstruction.measured_points``).
        world_pose: 4x4 initial object-to-world pose (the click box, or a hand-placed one).
        size_m: (3,) initial box extents.
        class_id: the object's class (templates, symmetry).
        model: the instance's scan (``object_model.load_scan``); None: the class template.
        plane: the support plane (its points are left out).
        settings: see ``RefineSettings``.

    Raises:
        ValueError: fewer than 20 scene points in the object's box.
    """
    import open3d as o3d

    points = np.asarray(points, dtype=np.float64)
    index = object_points(points, world_pose, size_m, plane, settings=settings)
    if len(index) < 20:
        raise ValueError(f"only {len(index)} scene points in the object's box: place it on the object first")
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[index]))
    warnings = list(model.warnings) if model is not None else []
    best = None
    scan_target = _model_cloud(model, settings.model_points)[0] if model is not None else None
    for pose, size in _yaw_hypotheses(world_pose, size_m, class_id, settings.yaw_hypotheses):
        if model is not None:
            candidate_model, target = model, scan_target
            pose, fitness, rmse = _icp(source, target, pose, settings.distances_m)
        else:
            distances = settings.distances_m
            if is_symmetric(class_id):
                distances = tuple(d for d in distances if d >= settings.round_template_distance_m)
            for _ in range(settings.resize_rounds):
                candidate_model = category_template(class_id, size)
                target, target_parts = _model_cloud(candidate_model, settings.model_points)
                pose, fitness, rmse = _icp(source, target, pose, distances)
                upright = settings.upright_template and plane is not None
                if upright:
                    pose = stand_upright(pose, size, plane)
                local = transform_points(np.linalg.inv(pose), points[index])
                if class_id == MUG:
                    size = _resize_mug(local, candidate_model, np.asarray(target.points), target_parts, size,
                                       distance_m=settings.distances_m[1], max_step=settings.max_resize_step)
                else:
                    size = _resize(local, np.asarray(target.points), size, distance_m=settings.distances_m[1],
                                   max_step=settings.max_resize_step)
                if is_symmetric(class_id):  # round: one diameter, from the better-seen axis (the larger)
                    size[0] = size[2] = max(size[0], size[2])
                if upright:  # standing on the table, its height is the top's height above its footprint
                    footprint = np.all(np.abs(local[:, [0, 2]]) <= size[[0, 2]] / 2, axis=1)
                    if footprint.sum() >= 20:
                        heights = plane.height(points[index][footprint])
                        size[1] = float(np.percentile(heights, settings.top_percentile))
            candidate_model = category_template(class_id, size)
            target, _ = _model_cloud(candidate_model, settings.model_points)
            pose, fitness, rmse = _icp(source, target, pose, distances[-2:])
            if settings.upright_template and plane is not None:
                pose = stand_upright(pose, size, plane)
                fitness, rmse = _evaluate(source, target, pose, distances[-1])
        # which start won: the lowest truncated quadratic cost at a loose distance, where a handle
        # or a lens that only roughly matches the template's still counts (at the fine distance only
        # the body does, the same on every side); a point beyond it costs as much as one at it
        coverage, near_rmse = _evaluate(source, target, pose, settings.select_distance_m)
        cost = (1 - coverage) * settings.select_distance_m ** 2 + coverage * near_rmse ** 2
        if best is None or cost < best[0]:
            best = (cost, pose, candidate_model, fitness, rmse)
    _, pose, chosen, fitness, rmse = best
    if fitness < 0.5:
        warnings.append(f"weak fit: only {100 * fitness:.0f}% of the object's scene points lie on the model")
    return Refinement(pose, np.asarray(chosen.size_m, dtype=np.float64), chosen, fitness, rmse, len(index),
                      tuple(warnings))
