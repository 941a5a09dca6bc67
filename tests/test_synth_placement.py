"""Support-plane detection and context-aware placement on procedural tabletops."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from nocs_studio.categories import BOWL, CAMERA, LAPTOP, MUG
from nocs_studio.geometry import CAMERA_INTRINSICS, project, transform_points
from nocs_studio.synth.background import Background
from nocs_studio.synth.materials import sample_material
from nocs_studio.synth.placement import detect_support_plane, floating_poses, place_on_plane
from nocs_studio.synth.render import SceneObject, pixel_rays, render
from nocs_studio.synth.scenes import sample_tabletop
from nocs_studio.synth.shapes import make_shape

K = CAMERA_INTRINSICS.scaled(0.25)


@pytest.fixture(scope="module")
def tabletop():
    return sample_tabletop(np.random.default_rng(3), intrinsics=K)


def _shapes():
    return [make_shape(c, i) for c, i in ((LAPTOP, 2), (BOWL, 0), (CAMERA, 1), (MUG, 3), (0, 4), (0, 31))]  # two small boxes


def _hull_2d(points_2d):
    hull = ConvexHull(points_2d)
    return points_2d[hull.vertices]


def _separated(a, b):
    """Two convex polygons are disjoint iff one of their edge normals separates them (SAT)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for normal in np.stack([-edges[:, 1], edges[:, 0]], axis=1):
            if (a @ normal).max() < (b @ normal).min() or (b @ normal).max() < (a @ normal).min():
                return True
    return False


def test_detects_the_table_plane(tabletop):
    support = detect_support_plane(tabletop.background, seed=1)
    assert support is not None
    true_normal, true_offset = tabletop.table_plane[:3], tabletop.table_plane[3]
    assert np.degrees(np.arccos(min(1.0, support.normal @ true_normal))) < 0.05
    assert abs(support.plane[3] - true_offset) < 5e-4
    assert support.mask.mean() > 0.1
    points = pixel_rays(K) * tabletop.background.depth_m.reshape(-1, 1)
    heights = points[support.mask.reshape(-1)] @ true_normal + true_offset
    assert np.abs(heights).max() < 0.008
    again = detect_support_plane(tabletop.background, seed=1)
    np.testing.assert_array_equal(again.plane, support.plane)  # deterministic to the bit
    np.testing.assert_array_equal(again.mask, support.mask)


def test_no_plane_in_a_frontal_wall(tabletop):
    depth = np.full((K.height, K.width), 1.5, dtype=np.float32)
    wall = Background(tabletop.background.rgb, depth, K, tabletop.background.lighting, tabletop.background.up)
    assert detect_support_plane(wall) is None


def test_objects_rest_on_the_plane_upright_without_overlaps(tabletop):
    support = detect_support_plane(tabletop.background, seed=1)
    shapes = _shapes()
    poses = place_on_plane(shapes, support, K, np.random.default_rng(0))
    placed = [(s, p) for s, p in zip(shapes, poses) if p is not None]
    assert len(placed) >= 5
    normal, offset = tabletop.table_plane[:3], tabletop.table_plane[3]  # the true table, not the detected one
    footprints = []
    for shape, pose in placed:
        vertices = transform_points(pose.rt, shape.mesh.vertices)
        heights = vertices @ normal + offset
        assert abs(heights.min()) < 0.002, shape.model_id  # resting: lowest point on the table
        assert pose.rotation[:, 1] @ normal > 1 - 1e-9  # upright: object y is the table's up
        assert pose.scale == shape.scale_m
        footprints.append(vertices - np.outer(heights, normal))  # projected onto the table
        uv = project(vertices.mean(axis=0, keepdims=True), K)[0]
        assert 0 <= uv[0] < K.width and 0 <= uv[1] < K.height
    # compare footprints in one in-plane frame
    e1 = np.cross(normal, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    hulls = [_hull_2d(np.stack([f @ e1, f @ e2], axis=1)) for f in footprints]
    for i in range(len(hulls)):
        for j in range(i + 1, len(hulls)):
            assert _separated(hulls[i], hulls[j]), (placed[i][0].model_id, placed[j][0].model_id)
    # and every object shows in a render over the background
    rng = np.random.default_rng(1)
    objects = [SceneObject(s, p, sample_material(s, rng), k + 1) for k, (s, p) in enumerate(placed)]
    out = render(objects, K, background=tabletop.background)
    assert all(out.pixel_counts[k + 1] > 0 for k in range(len(placed)))


def test_placement_is_deterministic(tabletop):
    support = detect_support_plane(tabletop.background, seed=1)
    a = place_on_plane(_shapes(), support, K, np.random.default_rng(5))
    b = place_on_plane(_shapes(), support, K, np.random.default_rng(5))
    for p, q in zip(a, b):
        assert (p is None) == (q is None)
        if p is not None:
            np.testing.assert_array_equal(p.rt, q.rt)


def test_no_free_surface_places_nothing(tabletop):
    support = detect_support_plane(tabletop.background, seed=1)
    blocked = type(support)(support.plane, np.zeros_like(support.mask))
    assert place_on_plane(_shapes()[:2], blocked, K, np.random.default_rng(0)) == [None, None]


def test_floating_poses_are_random_and_in_view():
    shapes = _shapes()
    poses = floating_poses(shapes, K, np.random.default_rng(2))
    assert all(p is not None for p in poses)
    ups = np.array([p.rotation[:, 1] for p in poses])
    assert np.ptp(ups, axis=0).max() > 0.5  # not all upright: random orientations
    centres = np.array([p.translation for p in poses])
    assert ((centres[:, 2] >= 0.45) & (centres[:, 2] <= 1.3)).all()
    uv = project(centres, K)
    assert ((uv >= 0) & (uv < [K.width, K.height])).all()
    for i in range(len(poses)):
        for j in range(i + 1, len(poses)):
            assert np.linalg.norm(centres[i] - centres[j]) >= (shapes[i].scale_m + shapes[j].scale_m) / 2


def test_bottles_sometimes_lie_on_their_side_and_still_touch(tabletop, monkeypatch):
    from nocs_studio.categories import BOTTLE
    from nocs_studio.synth import placement

    monkeypatch.setitem(placement.LYING_PROBABILITY, BOTTLE, 1.0)
    support = detect_support_plane(tabletop.background, seed=1)
    shapes = [make_shape(BOTTLE, i) for i in (0, 1, 2)]
    poses = place_on_plane(shapes, support, K, np.random.default_rng(3))
    normal, offset = tabletop.table_plane[:3], tabletop.table_plane[3]
    assert sum(p is not None for p in poses) >= 2
    for shape, pose in zip(shapes, poses):
        if pose is None:
            continue
        assert abs(pose.rotation[:, 1] @ normal) < 1e-6  # the bottle's axis lies in the table plane
        heights = transform_points(pose.rt, shape.mesh.vertices) @ normal + offset
        assert abs(heights.min()) < 0.002


@pytest.mark.parametrize("lying", [False, True])
def test_footprint_radius_is_the_turned_meshes_radius_at_every_yaw(lying):
    from nocs_studio.categories import BOTTLE
    from nocs_studio.synth import placement

    # placement rules spots out with this yaw-free radius before it turns the mesh: it must be
    # the radius about the plane normal that the turned mesh has, whatever the yaw and plane
    shape = make_shape(BOTTLE, 5)
    normal = np.array([0.1, -0.95, 0.2])
    normal /= np.linalg.norm(normal)
    basis = placement._basis_on_plane(normal)
    expected = placement._footprint_radius(shape, lying)
    for yaw in np.linspace(0.0, 2.0 * np.pi, 7):
        c, s = np.cos(yaw), np.sin(yaw)
        rotation = basis @ np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        if lying:
            rotation = rotation @ placement._SIDE
        metric = shape.scale_m * np.asarray(shape.mesh.vertices) @ rotation.T
        across = metric - np.outer(metric @ normal, normal)
        assert np.linalg.norm(across, axis=1).max() == pytest.approx(expected, rel=1e-12)
    assert (expected != placement._footprint_radius(shape, not lying))  # a bottle is taller than wide


def test_placement_draws_the_same_poses_with_and_without_the_early_overlap_test(tabletop, monkeypatch):
    from nocs_studio.synth import placement

    support = detect_support_plane(tabletop.background, seed=0)
    shapes = sorted(_shapes() * 2, key=lambda s: -s.scale_m)  # crowded: most spots overlap
    fast = place_on_plane(shapes, support, K, np.random.default_rng(8))
    # a footprint radius of zero lets every spot through to the exact test on the turned mesh
    monkeypatch.setattr(placement, "_footprint_radius", lambda shape, lying: 0.0)
    slow = place_on_plane(shapes, support, K, np.random.default_rng(8))
    assert sum(p is not None for p in fast) >= 3 and sum(p is None for p in fast) >= 1
    for a, b in zip(fast, slow):
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a.rotation, b.rotation)
            np.testing.assert_array_equal(a.translation, b.translation)
