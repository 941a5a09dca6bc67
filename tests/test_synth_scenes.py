"""Procedural tabletop backgrounds and the sensor noise models."""

from __future__ import annotations

import numpy as np
import pytest

from nocs_studio.geometry import CAMERA_INTRINSICS
from nocs_studio.synth.background import normals_from_depth
from nocs_studio.synth.render import pixel_rays
from nocs_studio.synth.scenes import WORLD_UP, hand_held_camera, sample_tabletop
from nocs_studio.synth.sensor_noise import DepthNoise, depth_edges, depth_sigma, noisy_color, noisy_depth

K = CAMERA_INTRINSICS.scaled(0.25)


@pytest.fixture(scope="module")
def scenes():
    return [sample_tabletop(np.random.default_rng(seed), intrinsics=K) for seed in (0, 1, 2)]


def test_same_seed_same_background(scenes):
    again = sample_tabletop(np.random.default_rng(1), intrinsics=K)
    np.testing.assert_array_equal(again.background.rgb, scenes[1].background.rgb)
    np.testing.assert_array_equal(again.background.depth_m, scenes[1].background.depth_m)
    assert not np.array_equal(scenes[0].background.rgb, scenes[1].background.rgb)


def test_tabletop_views_are_plausible(scenes):
    for scene in scenes:
        bg = scene.background
        assert (bg.depth_m > 0).all()  # a closed room: every ray hits something
        assert 0.45 <= scene.table_top_z <= 0.8
        plane = scene.table_plane
        assert plane[3] > 0.2  # the camera is above the table
        assert np.dot(bg.up, [0.0, 0.0, 1.0]) < -np.sin(np.radians(25))  # looking down at it
        points = pixel_rays(K) * bg.depth_m.reshape(-1, 1)
        on_table = np.abs(points @ plane[:3] + plane[3]) < 0.005
        assert on_table.mean() >= 0.15
        assert 1 <= len(bg.lighting.lights) <= 4
        for light in bg.lighting.lights:
            assert light.position @ plane[:3] + plane[3] > 0.3  # lights above the table
        world = bg.camera_to_world
        np.testing.assert_allclose(world[:3, :3] @ bg.up, WORLD_UP, atol=1e-12)


def test_stored_normals_match_the_depth(scenes):
    bg = scenes[0].background
    estimated = normals_from_depth(bg.depth_m, K)
    on_table = np.abs(pixel_rays(K) * bg.depth_m.reshape(-1, 1) @ scenes[0].table_plane[:3] + scenes[0].table_plane[3]).reshape(K.height, K.width) < 1e-4
    interior = np.zeros_like(on_table)
    interior[1:-1, 1:-1] = on_table[1:-1, 1:-1] & on_table[:-2, 1:-1] & on_table[2:, 1:-1] & on_table[1:-1, :-2] & on_table[1:-1, 2:]
    assert interior.sum() > 1000
    agree = np.einsum("hwc,hwc->hw", estimated, bg.normals)[interior]
    assert agree.min() > 0.999


def test_hand_held_camera_aims_down_at_the_point():
    look_at = np.array([0.1, -0.2, 0.7])
    for seed in range(5):
        pose = hand_held_camera(np.random.default_rng(seed), look_at)
        rotation, eye = pose[:3, :3], pose[:3, 3]
        np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
        assert np.linalg.det(rotation) > 0
        distance = np.linalg.norm(eye - look_at)
        assert 0.55 <= distance <= 1.25
        forward = rotation[:, 2]
        to_point = (look_at - eye) / distance
        assert np.degrees(np.arccos(forward @ to_point)) < 10.0
        elevation = np.degrees(np.arcsin((eye - look_at)[2] / distance))
        assert 30.0 <= elevation <= 70.0


def test_depth_noise_follows_the_sensor_model():
    rng = np.random.default_rng(0)
    noise = DepthNoise(random_dropout=0.0, edge_dropout=0.0)
    for z in (0.6, 2.0):
        clean = np.full((200, 200), z, dtype=np.float32)
        noisy = noisy_depth(clean, rng, noise=noise)
        millimetres = noisy.astype(np.float64) * 1000.0
        np.testing.assert_allclose(millimetres, np.round(millimetres), atol=1e-3)  # whole mm
        sigma = float(depth_sigma(np.array(z), noise))
        measured = (noisy - clean).std()
        assert measured == pytest.approx(np.sqrt(sigma**2 + 0.001**2 / 12), rel=0.1)


def test_depth_dropout_at_edges_and_on_marked_surfaces():
    clean = np.full((60, 80), 1.0, dtype=np.float32)
    clean[20:40, 30:50] = 0.7  # a box in front of a wall
    noise = DepthNoise(random_dropout=0.0, edge_dropout=1.0)
    noisy = noisy_depth(clean, np.random.default_rng(1), noise=noise)
    edges = depth_edges(clean, noise.edge_jump_m)
    assert edges.sum() == (4 * 20 - 4) + 4 * 20  # the box's outer ring of pixels and the wall's ring around it
    assert (noisy[edges] == 0).all() and (noisy[~edges] > 0).all()
    glass = np.zeros_like(clean)
    glass[:, :40] = 0.5
    dropped = noisy_depth(clean, np.random.default_rng(2), dropout=glass, noise=DepthNoise(random_dropout=0.0, edge_dropout=0.0)) == 0
    assert dropped[:, :40].mean() == pytest.approx(0.5, abs=0.06)
    assert not dropped[:, 40:].any()
    assert (noisy_depth(np.zeros((4, 4)), np.random.default_rng(0)) == 0).all()


def test_camera_noise_is_seeded_and_bounded():
    rgb = np.tile(np.linspace(0, 255, 64, dtype=np.uint8)[None, :, None], (48, 1, 3))
    a = noisy_color(rgb, np.random.default_rng(3))
    b = noisy_color(rgb, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.uint8 and a.shape == rgb.shape
    assert np.abs(a.astype(int) - rgb.astype(int)).mean() < 30
    assert not np.array_equal(a, rgb)


def test_camera_exposure_table_matches_the_formula():
    """Gain and gamma come from a table: exact on an unblurred image, within a level after a blur."""
    import cv2

    from nocs_studio.synth.sensor_noise import CameraNoise

    rgb = np.random.default_rng(0).integers(0, 256, size=(40, 50, 3), dtype=np.uint8)
    for blur in ((0.0, 0.0), (0.8, 0.8)):
        noise = CameraNoise(blur_sigma_px=blur, noise_sigma=(0.0, 0.0), gamma=(0.85, 1.15), gain=(0.85, 1.1))
        for seed in range(5):
            out = noisy_color(rgb, np.random.default_rng(seed), noise=noise)
            draws = np.random.default_rng(seed)
            sigma, gain, gamma = draws.uniform(*blur), draws.uniform(*noise.gain), draws.uniform(*noise.gamma)
            image = rgb.astype(np.float64) / 255.0
            if sigma > 0.3:
                image = cv2.GaussianBlur(image.astype(np.float32), (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT).astype(np.float64)
            expected = np.round(255.0 * np.clip(image * gain, 0.0, 1.0) ** gamma)
            difference = np.abs(out.astype(int) - expected)
            if sigma > 0.3:
                assert difference.max() <= 1 and (difference > 0).mean() < 0.01
            else:
                assert difference.max() == 0


def test_depth_edges_of_a_step_and_a_hole():
    depth = np.full((6, 7), 2.0)
    depth[:, 4:] = 1.0  # a step of 1 m between columns 3 and 4
    depth[1, 1] = 0.0  # a hole: its neighbours are edges, the hole itself has no depth
    depth[4, 1] = 2.05  # 5 cm on 2 m: under 3% of the depth, not an edge
    edges = depth_edges(depth, 0.02)
    expected = np.zeros_like(edges)
    expected[:, 3:5] = True
    expected[[0, 2, 1, 1], [1, 1, 0, 2]] = True
    np.testing.assert_array_equal(edges, expected)


def test_box_surface_is_a_closed_tiled_box():
    import trimesh

    from nocs_studio.synth.scenes import box_surface

    extents = np.array([16.0, 0.05, 2.8])  # a floor-sized slab
    vertices, faces = box_surface(extents, tile_m=1.0)
    mesh = trimesh.Trimesh(vertices, faces, process=True)  # merges the shared edge vertices
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(np.prod(extents))  # outward winding: a positive volume
    assert mesh.area == pytest.approx(2 * (16.0 * 0.05 + 16.0 * 2.8 + 0.05 * 2.8))
    np.testing.assert_allclose(mesh.bounds, [-extents / 2, extents / 2])
    edges = np.linalg.norm(mesh.vertices[mesh.edges_unique[:, 0]] - mesh.vertices[mesh.edges_unique[:, 1]], axis=1)
    assert edges.max() <= np.sqrt(2.0) + 1e-9  # cells of at most 1 m x 1 m (their diagonals)
    assert len(box_surface(np.array([0.3, 0.2, 0.1]))[1]) == 12  # a small box: two triangles a face


def _reference_hash(ix, iy, iz, seed):
    """The lattice hash as specified: 64-bit products, every step masked to 32 bits."""
    h = (ix.astype(np.int64) * 73856093) ^ (iy.astype(np.int64) * 19349663) ^ (iz.astype(np.int64) * 83492791)
    h = (h ^ ((int(seed) * 2654435761) & 0xFFFFFFFF)) & 0xFFFFFFFF
    h = ((h ^ (h >> 16)) * 0x45D9F3B) & 0xFFFFFFFF
    h = ((h ^ (h >> 16)) * 0x45D9F3B) & 0xFFFFFFFF
    h ^= h >> 16
    return (h & 0xFFFFFF).astype(np.float64) / float(0x1000000)


def test_texture_noise_equals_the_64_bit_lattice_hash():
    from nocs_studio.synth.textures import _lattice_hash, value_noise

    # the 32-bit wrapping arithmetic must give the 64-bit masked formula's values exactly,
    # negative and large lattice coordinates included (the textures of every dataset depend on it)
    rng = np.random.default_rng(4)
    ix, iy, iz = (rng.integers(-(2**40), 2**40, size=500) for _ in range(3))
    for seed in (0, 5, -3, 2**33 + 1):
        np.testing.assert_array_equal(_lattice_hash(ix, iy, iz, seed), _reference_hash(ix, iy, iz, seed))
    # value noise at lattice points is the hash there; between them the smoothstep-faded blend
    points = rng.uniform(-30.0, 30.0, size=(400, 3))
    frequency = 2.0
    cell = np.floor(points * frequency)
    corners = cell.astype(np.int64)
    np.testing.assert_allclose(value_noise(cell / frequency, frequency, seed=9), _reference_hash(*corners.T, 9), rtol=0, atol=1e-12)
    f = points * frequency - cell
    f = f * f * (3.0 - 2.0 * f)
    expected = np.zeros(len(points))
    for d in np.ndindex(2, 2, 2):
        weight = np.prod(np.where(np.array(d) == 1, f, 1.0 - f), axis=1)
        expected += weight * _reference_hash(*(corners + d).T, 9)
    np.testing.assert_allclose(value_noise(points, frequency, seed=9), expected, rtol=0, atol=1e-12)


def test_sensor_noise_draws_a_standard_normal_from_its_quantile_table():
    from nocs_studio.synth.sensor_noise import standard_normal

    z = standard_normal(np.random.default_rng(0), (1000, 1000))
    assert z.dtype == np.float32 and z.shape == (1000, 1000)
    np.testing.assert_array_equal(z, standard_normal(np.random.default_rng(0), (1000, 1000)))
    z = z.astype(np.float64)
    assert abs(z.mean()) < 0.005 and z.std() == pytest.approx(1.0, abs=0.005)
    assert (np.abs(z) > 2.0).mean() == pytest.approx(0.0455, abs=0.002)  # the normal's tails
    assert (np.abs(z) > 3.0).mean() == pytest.approx(0.0027, abs=0.0003)
    assert np.abs(z).max() < 4.4
