"""Raycast rendering: analytic depth, exact NOCS, instance ids and occlusion, shadows, handles."""

from __future__ import annotations

import numpy as np
import pytest

from nocs_studio.categories import MUG
from nocs_studio.geometry import CAMERA_INTRINSICS, ObjectPose, backproject, rotation_from_axis_angle
from nocs_studio.synth.background import Background, normals_from_depth
from nocs_studio.synth.materials import plain_material, sample_material
from nocs_studio.synth.render import SceneObject, pixel_rays, render
from nocs_studio.synth.shading import Light, Lighting
from nocs_studio.synth.shapes import canonicalise, make_shape
from nocs_studio.synth.shapes.parts import box

K = CAMERA_INTRINSICS.scaled(0.25)  # 160 x 120
UP = np.array([0.0, -1.0, 0.0])  # camera y points down


def _lighting(position=(0.0, -2.0, 0.0), ambient=0.2):
    return Lighting((Light(np.array(position, dtype=float), np.array([0.8, 0.8, 0.8])),), np.full(3, ambient), UP)


def _cube(size_m=(0.2, 0.2, 0.2)):
    size = np.asarray(size_m, dtype=float)
    return canonicalise([box(-size / 2, size / 2, "box")], class_id=0, instance_id=0, name="box", split="train")


def _place(shape, rotation, translation, instance_id=1, color=(0.5, 0.5, 0.5)):
    pose = ObjectPose(shape.class_id, rotation, translation, shape.scale_m, shape.extents)
    return SceneObject(shape, pose, plain_material(shape, color), instance_id)


def _plane_background(normal, offset, *, lighting, gray=128):
    """A textureless plane n . p + offset = 0 (n facing the camera) filling the view where hit."""
    normal = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    rays = pixel_rays(K)
    with np.errstate(divide="ignore"):
        t = -offset / (rays @ normal)
    depth = np.where(np.isfinite(t) & (t > 0), t, 0.0).reshape(K.height, K.width).astype(np.float32)
    rgb = np.full((K.height, K.width, 3), gray, dtype=np.uint8)
    normals = np.broadcast_to(normal, (K.height, K.width, 3)).astype(np.float32)
    return Background(rgb, depth, K, lighting, UP, normals=normals)


def test_depth_of_a_cube_face_is_analytic():
    cube = _cube()
    out = render([_place(cube, np.eye(3), [0.0, 0.0, 1.0])], K, lighting=_lighting())
    hit = out.instance_ids == 1
    np.testing.assert_allclose(out.depth_m[hit], 0.9, atol=1e-6)  # front face at z = 1 - 0.1
    v, u = np.mgrid[0 : K.height, 0 : K.width]
    inside = (np.abs(u - K.cx) < K.fx * 0.1 / 0.9 - 0.5) & (np.abs(v - K.cy) < K.fy * 0.1 / 0.9 - 0.5)
    outside = (np.abs(u - K.cx) > K.fx * 0.1 / 0.9 + 0.5) | (np.abs(v - K.cy) > K.fy * 0.1 / 0.9 + 0.5)
    assert hit[inside].all() and not hit[outside].any()
    assert (out.depth_m[~hit] == 0).all() and (out.object_depth_m == out.depth_m).all()


def test_depth_of_a_tilted_plane_is_analytic():
    """A slab turned 35 deg about x: z-depth along each pixel ray is -d / (n . ray)."""
    slab = _cube((1.2, 1.2, 0.02))
    rotation = rotation_from_axis_angle([1.0, 0.0, 0.0], np.radians(35.0))
    translation = np.array([0.02, -0.01, 1.2])
    out = render([_place(slab, rotation, translation)], K, lighting=_lighting())
    normal = rotation @ [0.0, 0.0, -1.0]  # the face towards the camera
    offset = -normal @ (translation + rotation @ [0.0, 0.0, -0.01])
    rays = pixel_rays(K).reshape(K.height, K.width, 3)
    expected = -offset / (rays @ normal)
    face = (out.instance_ids == 1) & (np.abs(out.normals @ normal - 1.0) < 1e-6)
    assert face.sum() > 0.5 * K.width * K.height
    np.testing.assert_allclose(out.depth_m[face], expected[face], rtol=2e-6)


@pytest.mark.parametrize("class_id", [MUG, 1, 3, 5])
def test_nocs_equals_the_inverse_pose_of_the_surface_point(class_id):
    """NOCS is linear over each triangle and the pose is affine: rendered NOCS = pose^-1(point)."""
    shape = make_shape(class_id, 4)
    rotation = rotation_from_axis_angle([0.3, 1.0, 0.2], 2.0)
    translation = np.array([0.03, 0.02, 0.6])
    obj = SceneObject(shape, ObjectPose(class_id, rotation, translation, shape.scale_m, shape.extents), sample_material(shape, np.random.default_rng(0)), 3)
    out = render([obj], K, lighting=_lighting())
    mask = out.instance_ids == 3
    assert mask.sum() > 300
    points, (rows, cols) = backproject(out.depth_m, K, mask)
    expected = (points - translation) @ rotation / shape.scale_m + 0.5
    np.testing.assert_allclose(out.nocs[rows, cols], expected, atol=2e-5)
    assert out.nocs[mask].min() >= -1e-6 and out.nocs[mask].max() <= 1 + 1e-6
    assert (out.nocs[~mask] == 0).all()


def test_known_surface_point_nocs_at_its_pixel():
    """The centre of the cube's front face projects to the principal point and has NOCS (0.5, 0.5, 0)."""
    cube = _cube()
    k = CAMERA_INTRINSICS.scaled(0.25)
    out = render([_place(cube, np.eye(3), [0.0, 0.0, 1.0])], k, lighting=_lighting())
    u, v = int(round(k.cx)), int(round(k.cy))
    # pixel (u, v) looks at x = (u - cx) / fx * 0.9 on the face z = -0.1 (object frame)
    x = (u - k.cx) / k.fx * 0.9
    y = (v - k.cy) / k.fy * 0.9
    np.testing.assert_allclose(out.nocs[v, u], [x / cube.scale_m + 0.5, y / cube.scale_m + 0.5, 0.5 - 0.1 / cube.scale_m], atol=1e-6)


def test_ids_occlusion_and_background_depth_test():
    near, far, hidden = _cube((0.1, 0.1, 0.1)), _cube((0.2, 0.2, 0.2)), _cube((0.1, 0.1, 0.1))
    lighting = _lighting()
    background = _plane_background([0, 0, -1.0], 1.5, lighting=lighting)  # a wall at z = 1.5
    objects = [
        _place(near, np.eye(3), [0.0, 0.0, 0.8], instance_id=1),
        _place(far, np.eye(3), [0.1, 0.0, 1.2], instance_id=2),
        _place(hidden, np.eye(3), [-0.3, 0.0, 1.7], instance_id=3),  # behind the wall
    ]
    out = render(objects, K, background=background)
    assert set(np.unique(out.instance_ids)) == {0, 1, 2}
    assert out.pixel_counts[3] == 0
    # pixel at the principal point: the near cube covers it although the far one is behind too
    v, u = int(round(K.cy)), int(round(K.cx)) + 3
    assert out.instance_ids[v, u] == 1 and out.depth_m[v, u] == pytest.approx(0.75, abs=1e-6)
    far_only = out.instance_ids == 2
    np.testing.assert_allclose(out.depth_m[far_only], 1.1, atol=1e-6)
    wall = out.instance_ids == 0
    np.testing.assert_allclose(out.depth_m[wall], 1.5, atol=1e-6)
    assert (out.object_depth_m[wall] == 0).all()
    assert out.pixel_counts[1] == (out.instance_ids == 1).sum()
    pasted = render(objects, K, background=background, depth_test=False)
    assert pasted.pixel_counts[3] > 0  # the non-context mode pastes over the wall
    front = (pasted.instance_ids == 3) & (pasted.normals[..., 2] < -0.999)
    np.testing.assert_allclose(pasted.depth_m[front], 1.65, atol=1e-6)  # its front face, behind the wall


def test_objects_shadow_the_table_away_from_the_light():
    """A cube on a table lit from the upper left darkens the table on its lower right only."""
    lighting = Lighting((Light(np.array([-0.8, -0.5, 0.9]), np.array([0.9, 0.9, 0.9])),), np.full(3, 0.15), UP)
    table = _plane_background([0.0, -1.0, 0.0], 0.3, lighting=lighting)  # floor y = +0.3 (below)
    cube = _cube((0.1, 0.1, 0.1))
    centre = np.array([0.0, 0.25, 1.0])  # resting on the table (bottom at y = 0.3)
    out = render([_place(cube, np.eye(3), centre)], K, background=table)
    bare = render([], K, background=table)
    # where the shadow of the cube's top centre falls: the line from the light through it hits y = 0.3
    light = lighting.lights[0].position
    top = centre + [0.0, -0.05, 0.0]
    shadow_point = light + (top - light) * (0.3 - light[1]) / (top[1] - light[1])
    lit_point = centre + (centre - shadow_point) * [1.0, 0.0, 1.0] + [0, 0.05, 0]  # mirrored towards the light
    for point, darker in ((shadow_point, True), (lit_point, False)):
        u = int(round(K.fx * point[0] / point[2] + K.cx))
        v = int(round(K.fy * point[1] / point[2] + K.cy))
        assert out.instance_ids[v, u] == 0
        a, b = out.rgb[v, u].astype(int).mean(), bare.rgb[v, u].astype(int).mean()
        if darker:
            assert a < b - 20
        else:
            assert a == b
    assert (out.rgb.astype(int).sum(axis=2) <= bare.rgb.astype(int).sum(axis=2) + 3)[out.instance_ids == 0].all()


def test_supersampling_smooths_edges_and_keeps_labels():
    cube = _cube()
    rotation = rotation_from_axis_angle([0.0, 0.0, 1.0], 0.3)
    objects = [_place(cube, rotation, [0.0, 0.0, 1.0], color=(0.8, 0.8, 0.8))]
    lighting = _lighting(position=(0.0, 0.0, -5.0), ambient=0.0)  # frontal light: a flat face
    plain = render(objects, K, lighting=lighting)
    smooth = render(objects, K, lighting=lighting, supersample=3)
    np.testing.assert_array_equal(plain.instance_ids, smooth.instance_ids)
    np.testing.assert_array_equal(plain.depth_m, smooth.depth_m)
    levels_plain = np.unique(plain.rgb[..., 0])
    levels_smooth = np.unique(smooth.rgb[..., 0])
    assert len(levels_smooth) > len(levels_plain) + 5  # partially covered edge pixels blend
    interior = plain.instance_ids == 1
    interior[1:-1, 1:-1] &= interior[:-2, 1:-1] & interior[2:, 1:-1] & interior[1:-1, :-2] & interior[1:-1, 2:]
    assert np.abs(plain.rgb[interior].astype(int) - smooth.rgb[interior].astype(int)).max() <= 2


def test_mug_handle_visibility_from_rendered_handle_pixels():
    """Seen along -x the handle (at +x) faces the camera; seen along +x the body hides it."""
    mug = make_shape(MUG, 2)
    # camera looking along +z; object x axis towards the camera (-z) or away from it (+z)
    towards = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # columns: x->-z, y, z->x
    away = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    shown = render([_place(mug, towards, [0.0, 0.0, 0.5])], K, lighting=_lighting())
    hidden = render([_place(mug, away, [0.0, 0.0, 0.5])], K, lighting=_lighting())
    assert shown.handle_pixels[1] > 100 and shown.handle_visible(1)
    assert hidden.handle_pixels[1] == 0 and not hidden.handle_visible(1)
    side = render([_place(mug, np.eye(3), [0.0, 0.0, 0.5])], K, lighting=_lighting())
    assert side.handle_visible(1)  # handle to the right in profile


def test_normals_from_depth_of_a_plane():
    normal = np.array([0.0, -0.6, -0.8])
    background = _plane_background(normal, 1.0, lighting=_lighting())
    normals = normals_from_depth(background.depth_m, K)
    valid = background.depth_m > 0
    valid[[0, -1], :] = False
    valid[:, [0, -1]] = False
    np.testing.assert_allclose(normals[valid], np.broadcast_to(normal, normals[valid].shape), atol=1e-4)


def test_bad_arguments():
    cube = _cube()
    a = _place(cube, np.eye(3), [0, 0, 1.0], instance_id=1)
    with pytest.raises(ValueError):
        render([a, a], K, lighting=_lighting())
    with pytest.raises(ValueError):
        render([a], K)
    with pytest.raises(ValueError):
        render([a], K, lighting=_lighting(), supersample=0)


@pytest.mark.parametrize("class_id", [1, 2, 3, 4, 5, 6])
def test_fitter_recovers_the_rendered_pose_from_quantised_labels(class_id):
    """Render -> 8-bit NOCS + millimetre depth (as the files store them) -> fit: within 1 deg / 5 mm."""
    from nocs_studio.geometry import fit_similarity, rotation_angle_deg

    shape = make_shape(class_id, 6)
    rotation = rotation_from_axis_angle([0.4, 1.0, -0.3], 1.1)
    translation = np.array([-0.02, 0.03, 0.75])
    pose = ObjectPose(class_id, rotation, translation, shape.scale_m, shape.extents)
    out = render([SceneObject(shape, pose, plain_material(shape), 1)], K, lighting=_lighting())
    depth_mm = np.round(out.depth_m * 1000.0) / 1000.0
    nocs_8bit = np.round(out.nocs * 255.0) / 255.0
    points, (rows, cols) = backproject(depth_mm, K, out.instance_ids == 1)
    fit = fit_similarity(nocs_8bit[rows, cols], points, rng=0)
    assert rotation_angle_deg(fit.rotation, rotation) < 1.0
    assert np.linalg.norm(fit.translation - translation) < 0.005
    assert fit.scale == pytest.approx(shape.scale_m, rel=0.02)


def test_shadow_receivers_hold_every_shadowed_pixel():
    """The culling masks must contain every background pixel that full shadow rays find shadowed from their light."""
    from nocs_studio.synth.render import _ObjectScene, shadow_receivers
    from nocs_studio.synth.shading import blocked_lights

    lighting = Lighting(
        (Light(np.array([-0.8, -0.5, 0.9]), np.full(3, 0.5)), Light(np.array([0.6, -1.2, 1.6]), np.full(3, 0.4)), Light(np.array([0.0, -0.8, 2.4]), np.full(3, 0.3))),
        np.full(3, 0.15), UP,
    )
    table = _plane_background([0.0, -1.0, 0.0], 0.3, lighting=lighting)
    objects = []
    for k, (class_id, x, z) in enumerate([(MUG, -0.15, 1.0), (1, 0.1, 1.1), (5, 0.0, 1.5), (0, 0.25, 0.9)]):
        shape = make_shape(class_id, k)
        rotation = rotation_from_axis_angle([1.0, 0.0, 0.0], np.pi)  # NOCS y up -> camera -y
        centre = np.array([x, 0.3 - shape.scale_m * shape.extents[1] / 2, z])
        objects.append(_place(shape, rotation, centre, instance_id=k + 1))
    candidates = shadow_receivers(objects, lighting, table)
    assert candidates.shape == (3, K.height, K.width)
    assert candidates.any(axis=0).mean() < 0.6 and candidates.mean() < 0.4  # it does cull, tighter per light
    points = pixel_rays(K) * table.depth_m.reshape(-1, 1)
    normals = table.normals.reshape(-1, 3).astype(float)
    shadowed = blocked_lights(_ObjectScene(objects).scene, points, normals, lighting).reshape(3, K.height, K.width)
    assert (shadowed.sum(axis=(1, 2)) > 30).all()
    assert not (shadowed & ~candidates).any()


def test_block_sampled_shadows_match_full_shadow_rays():
    """One shadow ray per 2x2 block: exact on the traced pixels, the same shadows up to their edges."""
    from nocs_studio.synth.render import _block_blocked, _ObjectScene, block_visibility
    from nocs_studio.synth.shading import facing_lights, visibility

    lighting = Lighting((Light(np.array([-0.6, -1.0, 0.8]), np.full(3, 0.7)), Light(np.array([0.5, -1.4, 1.8]), np.full(3, 0.3))), np.full(3, 0.15), UP)
    table = _plane_background([0.0, -1.0, 0.0], 0.3, lighting=lighting)
    shape = make_shape(MUG, 3)
    rotation = rotation_from_axis_angle([1.0, 0.0, 0.0], np.pi)
    obj = _place(shape, rotation, np.array([0.0, 0.3 - shape.scale_m * shape.extents[1] / 2, 1.0]), instance_id=1)
    scene = _ObjectScene([obj]).scene
    mask = table.depth_m > 0
    mask[40:60, 50:70] = False  # a hole, like the pixels an object covers
    points = (pixel_rays(K) * table.depth_m.reshape(-1, 1))[mask.reshape(-1)]
    normals = table.normals.reshape(-1, 3).astype(float)[mask.reshape(-1)]
    full = visibility(scene, points, normals, lighting)
    blocks = block_visibility(scene, points, normals, lighting, mask, step=2)
    assert (~full).sum() > 100  # there are shadows
    rows, cols = np.nonzero(mask)
    top_left = (rows % 2 == 0) & (cols % 2 == 0)
    np.testing.assert_array_equal(blocks[:, top_left], full[:, top_left])
    assert (blocks != full).mean() < 0.01  # only along the shadow edges
    np.testing.assert_array_equal(block_visibility(scene, points, normals, lighting, mask, step=1), full)
    # a pixel that may not share its block's rays (another surface) traces its own
    facing = facing_lights(points, normals, lighting)
    alone = _block_blocked(scene, points, normals, lighting, np.flatnonzero(mask), mask.shape, facing, 2, same=lambda i, t: np.zeros(len(i), bool))
    np.testing.assert_array_equal(facing & ~alone, full)


def test_objects_share_shadow_rays_within_a_surface(monkeypatch):
    """Shadows cast on objects from 2x2 blocks: the same labels, and colours that differ from one
    ray per pixel only along the shadow edges."""
    from nocs_studio.synth import render as render_module

    k = CAMERA_INTRINSICS.scaled(0.5)
    lighting = Lighting((Light(np.array([1.2, -1.0, 0.9]), np.full(3, 0.8)),), np.full(3, 0.1), UP)
    mug = _place(make_shape(MUG, 2), rotation_from_axis_angle([0.0, 1.0, 0.0], 0.6), [0.0, 0.0, 0.8])
    wall = _place(_cube((0.05, 0.4, 0.3)), np.eye(3), [0.22, 0.0, 0.85], instance_id=2)  # between the mug and the light
    alone = render([mug], k, lighting=lighting)
    traced, rays = render_module.blocked_lights, []

    def counting(scene, points, normals, lighting, trace=None):
        rays.append(int(trace.sum()))
        return traced(scene, points, normals, lighting, trace)

    monkeypatch.setattr(render_module, "blocked_lights", counting)
    full = {}
    for step in (1, 2):
        monkeypatch.setattr(render_module, "SHADOW_STEP", step)
        rays.clear()
        full[step] = render([mug, wall], k, lighting=lighting)
        full[step, "rays"] = sum(rays)
    one, blocks = full[1], full[2]
    assert full[2, "rays"] < 0.45 * full[1, "rays"]
    on_mug = one.instance_ids == 1
    shadowed = on_mug & (one.rgb.astype(int).sum(axis=2) < alone.rgb.astype(int).sum(axis=2) - 30)
    assert shadowed.sum() > 200  # the wall shadows the mug
    for name in ("instance_ids", "nocs", "object_depth_m", "normals"):
        np.testing.assert_array_equal(getattr(blocks, name), getattr(one, name))
    differ = (blocks.rgb != one.rgb).any(axis=2)[one.instance_ids > 0]
    assert differ.mean() < 0.03


def test_a_pixel_across_an_object_edge_from_its_blocks_top_left_traces_its_own_shadow_rays(monkeypatch):
    """A bar in front of a panel that another box shadows: the panel's pixels whose block's
    top-left pixel is on the bar (or a depth step away) get exactly their own shadow rays."""
    from nocs_studio.synth import render as render_module

    k = CAMERA_INTRINSICS.scaled(0.5)
    lighting = Lighting((Light(np.array([0.6, -0.4, 0.0]), np.full(3, 0.8)),), np.full(3, 0.1), UP)
    objects = [
        _place(_cube((0.8, 0.6, 0.02)), np.eye(3), [0.0, 0.0, 1.3], instance_id=1),  # the panel
        _place(_cube((0.1, 0.1, 0.1)), np.eye(3), [0.25, -0.05, 1.05], instance_id=2),  # shadows it
        _place(_cube((0.02, 0.5, 0.02)), np.eye(3), [0.115, 0.0, 0.9], instance_id=3),  # across the shadow
    ]
    monkeypatch.setattr(render_module, "SHADOW_STEP", 1)
    one = render(objects, k, lighting=lighting)
    monkeypatch.setattr(render_module, "SHADOW_STEP", 2)
    blocks = render(objects, k, lighting=lighting)
    ids, depth = one.instance_ids, one.object_depth_m
    rows, cols = np.nonzero(ids > 0)
    top = (rows - rows % 2, cols - cols % 2)
    apart = (ids[top] != ids[rows, cols]) | (np.abs(depth[top] - depth[rows, cols]) > render_module.SHADOW_JOIN_DEPTH_M)
    apart &= ids[top] > 0
    assert apart.sum() > 100
    # (sharing the top-left's rays regardless would change 37 of them: checked by forcing it)
    np.testing.assert_array_equal(blocks.rgb[rows[apart], cols[apart]], one.rgb[rows[apart], cols[apart]])


def test_srgb_table_gives_the_formula_codes():
    from nocs_studio.synth.shading import _SRGB_EDGES, _srgb_formula, linear_from_srgb, srgb_from_linear

    codes = np.arange(256, dtype=np.uint8)
    np.testing.assert_array_equal(srgb_from_linear(linear_from_srgb(codes)), codes)  # every code comes back
    edges = _SRGB_EDGES[:-1]
    values = np.concatenate([
        np.random.default_rng(0).random(200_000) ** 2.4,  # dense near black, where the codes crowd
        edges, np.nextafter(edges, 0.0), np.nextafter(edges, 1.0),  # either side of every code's edge
        [0.0, 1.0, 0.0031308, 0.5],
    ])
    np.testing.assert_array_equal(srgb_from_linear(values), _srgb_formula(values))
    single = values.astype(np.float32)  # float32 input: the codes of the float64 formula at its values
    np.testing.assert_array_equal(srgb_from_linear(single), _srgb_formula(single.astype(np.float64)))
    np.testing.assert_array_equal(srgb_from_linear(np.array([-0.5, 7.0, np.nan, 0.0031308 * 0.5])), [0, 255, 0, 5])
    rgb = srgb_from_linear(np.full((4, 5, 3), 0.216))  # keeps its shape: mid grey is code 128
    assert rgb.shape == (4, 5, 3) and rgb.dtype == np.uint8 and (rgb == 128).all()


class _CountingScene:
    """An open3d scene that counts the shadow rays cast into it."""

    def __init__(self, scene):
        self.scene, self.rays = scene, 0

    def test_occlusions(self, rays, **kwargs):
        self.rays += rays.shape[0]
        return self.scene.test_occlusions(rays, **kwargs)


def test_shadow_rays_only_for_the_lights_a_surface_faces():
    from nocs_studio.synth.render import _ObjectScene
    from nocs_studio.synth.shading import blocked_lights, visibility

    # a cube at z = 1 between the origin side and a light at z = 3; a second light at z = -3
    occluder = _ObjectScene([_place(_cube((0.2, 0.2, 0.2)), np.eye(3), [0.0, 0.0, 1.0])])
    lighting = Lighting((Light(np.array([0.0, 0.0, 3.0]), np.ones(3)), Light(np.array([0.0, 0.0, -3.0]), np.ones(3))), np.zeros(3), UP)
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])  # towards the cube, away from it, beside it
    counting = _CountingScene(occluder.scene)
    lit = visibility(counting, points, normals, lighting)
    np.testing.assert_array_equal(lit, [[False, False, True], [False, True, False]])
    assert counting.rays == 3  # one ray per point and light it faces
    blocked = blocked_lights(counting, points, normals, lighting)
    np.testing.assert_array_equal(blocked, [[True, False, False], [False, False, False]])  # facing away is no cast shadow


def test_pixels_without_objects_or_shadows_keep_the_background_bytes():
    lighting = Lighting((Light(np.array([-0.8, -0.5, 0.9]), np.array([0.9, 0.9, 0.9])),), np.full(3, 0.15), UP)
    table = _plane_background([0.0, -1.0, 0.0], 0.3, lighting=lighting)
    texture = np.random.default_rng(5).integers(0, 256, size=table.rgb.shape, dtype=np.uint8)  # every code appears
    table = Background(texture, table.depth_m, K, lighting, UP, normals=table.normals)
    cube = _cube((0.1, 0.1, 0.1))
    out = render([_place(cube, np.eye(3), [0.0, 0.25, 1.0])], K, background=table)
    changed = np.any(out.rgb != texture, axis=2)
    assert (out.instance_ids > 0).sum() > 50
    darker = out.rgb.astype(int).sum(axis=2) < texture.astype(int).sum(axis=2)
    assert (changed & (out.instance_ids == 0)).sum() > 20  # the shadow
    assert not (changed & (out.instance_ids == 0) & ~darker).any()  # the background changes only by darkening
    assert (changed | (out.instance_ids == 0)).all()
    assert np.array_equal(render([], K, background=table).rgb, texture)


def test_traced_pixels_hold_every_pixel_that_sees_an_object():
    from nocs_studio.synth.render import _object_pixels, _ObjectScene

    objects = [
        _place(_cube((0.2, 0.1, 0.15)), rotation_from_axis_angle([1.0, 1.0, 0.3], 0.8), [0.1, -0.05, 0.9]),
        _place(make_shape(MUG, 1), rotation_from_axis_angle([0.0, 1.0, 0.0], 2.0), [-0.15, 0.05, 0.7], instance_id=2),
        _place(_cube(), np.eye(3), [0.3, 0.0, 0.25], instance_id=3),  # close, partly outside the view
    ]
    lighting = _lighting()
    scene = _ObjectScene(objects)
    pixels = _object_pixels(scene.vertices, K)
    everything = scene.trace(pixel_rays(K), lighting, np.arange(K.width * K.height), (K.height, K.width))
    assert len(everything.index) > 500
    assert np.isin(everything.index, pixels).all()  # no pixel that sees an object is skipped
    assert np.all(np.diff(pixels) > 0) and len(pixels) < 0.8 * K.width * K.height
    behind = _place(_cube(), np.eye(3), [0.0, 0.0, 0.05], instance_id=4)  # straddles the camera plane
    assert len(_object_pixels(_ObjectScene(objects + [behind]).vertices, K)) == K.width * K.height


def test_shade_matches_a_per_point_blinn_phong_reference():
    from nocs_studio.synth.shading import shade

    rng = np.random.default_rng(6)
    n = 300
    points = rng.uniform([-0.5, -0.5, 0.5], [0.5, 0.5, 1.5], size=(n, 3))
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals *= np.where(np.einsum("ij,ij->i", normals, points) > 0, -1.0, 1.0)[:, None]  # facing the camera
    albedo = rng.uniform(0.0, 1.0, size=(n, 3))
    specular = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0.1, 1.0, n))  # matte and glossy points
    shininess = rng.uniform(2.0, 80.0, n)
    lights = (Light(np.array([0.5, -2.0, 0.0]), np.array([0.9, 0.8, 0.7])), Light(np.array([-1.0, 0.5, 2.5]), np.array([0.3, 0.4, 0.5])))
    lighting = Lighting(lights, np.array([0.1, 0.12, 0.15]), UP)
    lit = rng.random((2, n)) < 0.7  # some points in shadow
    got = shade(points, normals, albedo, specular, shininess, lighting, lit)
    expected = np.zeros((n, 3))
    for i in range(n):
        p, nrm = points[i], normals[i]
        view = -p / np.linalg.norm(p)
        diffuse = (0.75 + 0.25 * nrm @ UP) * lighting.ambient
        highlight = np.zeros(3)
        for light, reaches in zip(lights, lit[:, i]):
            to_light = (light.position - p) / np.linalg.norm(light.position - p)
            cos_in = nrm @ to_light
            if not reaches or cos_in <= 0:
                continue
            diffuse = diffuse + cos_in * light.color
            half = (to_light + view) / np.linalg.norm(to_light + view)
            gain = specular[i] * (shininess[i] + 8.0) / (8.0 * np.pi)
            highlight += gain * max(nrm @ half, 0.0) ** shininess[i] * cos_in * light.color
        expected[i] = albedo[i] * diffuse + highlight
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-5)
    matte = shade(points, normals, albedo, np.zeros(n), shininess, lighting, lit)
    assert np.abs(got - matte).max() > 0.05  # the glossy points have highlights
