"""Procedural indoor tabletop backgrounds: a room, a table or desk, clutter, lights and a hand-held camera.

The world frame has z up and the floor at z = 0. A scene is a set of boxes with procedural
materials (wood, tiles, carpet, paint, cloth, marble) or photographs (``photos``: stone, brick,
carpet, photo wallpaper, posters on the walls), rendered once by raycasting into an RGB-D
``Background`` that carries its lights and its gravity direction in the camera frame. Objects are
then placed on the table by detecting it in the depth (``placement``), as for a real background.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..geometry import CAMERA_INTRINSICS, Intrinsics, rotation_from_axis_angle
from .background import Background
from .materials import PHOTO_PATTERNS, Finish, linear_from_hsv
from .photos import COLOUR_PHOTOS, photo_linear
from .raycasting import cast, new_scene, packed_rays
from .render import block_visibility, pixel_rays
from .shading import Light, Lighting, shade, srgb_from_linear

WORLD_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class SceneBox:
    """A box of the scene with its material.

    Attributes:
        center: (3,) world position.
        rotation: (3, 3) box axes in the world (columns).
        extents: (3,) size along the box axes.
        finish: its material; textures are evaluated at ``texture_scale`` times the box-frame point
            (so wood grain runs along the box's first axis).
        texture_offset: (3,) a shift of the texture coordinates (different boards of one wood).
    """

    center: np.ndarray
    rotation: np.ndarray
    extents: np.ndarray
    finish: Finish
    texture_offset: np.ndarray


@dataclass(frozen=True)
class TabletopScene:
    """A rendered procedural background and the ground truth about it.

    Attributes:
        background: the RGB-D image with its lighting and gravity.
        boxes: the scene geometry (world frame).
        table_top_z: height of the table surface above the floor (metres).
        table_plane: (4,) the table surface ``n . p + d = 0`` in the camera frame, n up.
        look_at: (3,) the world point the camera aims at (on the table).
    """

    background: Background
    boxes: tuple[SceneBox, ...]
    table_top_z: float
    table_plane: np.ndarray
    look_at: np.ndarray


def _axis_box(lo, hi, finish: Finish, rng: np.random.Generator) -> SceneBox:
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    return SceneBox((lo + hi) / 2, np.eye(3), hi - lo, finish, rng.uniform(-50, 50, size=3))


def _color(rng: np.random.Generator, hue: tuple[float, float], sat: tuple[float, float], val: tuple[float, float]) -> tuple[float, float, float]:
    return linear_from_hsv(float(rng.uniform(*hue)) % 1.0, float(rng.uniform(*sat)), float(rng.uniform(*val)))


def _wood(rng: np.random.Generator) -> Finish:
    base = _color(rng, (0.05, 0.11), (0.35, 0.7), (0.3, 0.8))
    dark = tuple(c * rng.uniform(0.35, 0.6) for c in base)
    return Finish(base, float(rng.uniform(0.05, 0.4)), float(rng.uniform(10, 60)), "wood", dark, float(rng.uniform(25, 70)), int(rng.integers(1 << 30)))


SCENE_PHOTO_PX = 512
"""Photographs on room surfaces keep this many pixels across (they fill much of the view)."""


def _photo_surface(rng: np.random.Generator, photo: str, tint: tuple[float, float, float], specular: float, per_metre: float) -> Finish:
    """A room surface printed with ``photo`` (``per_metre`` photo widths per metre), tinted."""
    return Finish(tint, specular, 20.0, "photo", (0.0, 0.0, 0.0), per_metre, int(rng.integers(1, 1 << 30)), photo=photo, photo_size=SCENE_PHOTO_PX)


def side_stream(rng: np.random.Generator) -> np.random.Generator:
    """A second random stream decided by ``rng``'s current state, without drawing from it.

    The room's photographs are chosen from it, so that the room's geometry, lights and camera
    (all drawn from ``rng``) stay those of the rooms before photographs existed, and so their cost.
    """
    state = int(rng.bit_generator.state["state"]["state"])  # PCG64's 128-bit state, read only
    return np.random.default_rng([0x70686F746F, state >> 64, state & 0xFFFFFFFFFFFFFFFF])


def _photo_or(finish: Finish, decor: np.random.Generator, chance: float, photo: Callable[[np.random.Generator], Finish]) -> Finish:
    """``photo(decor)`` with ``chance``, else ``finish`` (drawn before, whatever the choice)."""
    return photo(decor) if decor.random() < chance else finish


def _table_finish(rng: np.random.Generator, decor: np.random.Generator) -> Finish:
    # a stone or terrazzo top from the gravel photograph
    return _photo_or(_procedural_table_finish(rng), decor, 1 / 6, lambda d: _photo_surface(
        d, "gravel", _color(d, (0.0, 1.0), (0.0, 0.25), (0.75, 1.0)), 0.4, float(d.uniform(1.0, 3.0))))


def _procedural_table_finish(rng: np.random.Generator) -> Finish:
    kind = rng.choice(["wood", "wood", "laminate", "cloth", "marble"])
    if kind == "wood":
        return _wood(rng)
    if kind == "laminate":
        base = _color(rng, (0.0, 1.0), (0.0, 0.25), (0.35, 0.95))
        return Finish(base, 0.3, 30.0, "noise", tuple(c * 0.9 for c in base), float(rng.uniform(20, 60)), int(rng.integers(1 << 30)))
    if kind == "cloth":
        a = _color(rng, (0.0, 1.0), (0.3, 0.8), (0.4, 0.9))
        b = _color(rng, (0.0, 1.0), (0.0, 0.2), (0.8, 1.0))
        return Finish(a, 0.02, 5.0, str(rng.choice(["checker", "stripes"])), b, float(rng.uniform(5, 15)))
    base = _color(rng, (0.0, 1.0), (0.0, 0.08), (0.75, 0.95))
    return Finish(base, 0.6, 80.0, "noise", tuple(c * 0.6 for c in base), float(rng.uniform(5, 12)), int(rng.integers(1 << 30)))


def _floor_finish(rng: np.random.Generator, decor: np.random.Generator) -> Finish:
    def photo(d: np.random.Generator) -> Finish:  # brick paving, stone, or a felt carpet from the grass photograph
        name = str(d.choice(["brick", "gravel", "grass"]))
        tint = _color(d, (0.0, 1.0), (0.0, 0.5), (0.5, 1.0))
        return _photo_surface(d, name, tint, 0.1, {"brick": 0.7, "gravel": 0.6, "grass": 2.0}[name] * float(d.uniform(0.7, 1.4)))

    return _photo_or(_procedural_floor_finish(rng), decor, 0.2, photo)


def _procedural_floor_finish(rng: np.random.Generator) -> Finish:
    kind = rng.choice(["wood", "tiles", "carpet", "concrete"])
    if kind == "wood":
        return _wood(rng)
    if kind == "tiles":
        a = _color(rng, (0.0, 1.0), (0.0, 0.3), (0.4, 0.9))
        return Finish(a, 0.4, 40.0, "checker", tuple(c * rng.uniform(0.5, 0.9) for c in a), float(rng.uniform(2, 4)))
    if kind == "carpet":
        a = _color(rng, (0.0, 1.0), (0.1, 0.6), (0.2, 0.7))
        return Finish(a, 0.0, 1.0, "noise", tuple(c * 0.6 for c in a), float(rng.uniform(30, 80)), int(rng.integers(1 << 30)))
    a = _color(rng, (0.05, 0.15), (0.0, 0.1), (0.4, 0.7))
    return Finish(a, 0.1, 10.0, "noise", tuple(c * 0.75 for c in a), float(rng.uniform(3, 8)), int(rng.integers(1 << 30)))


def _wall_finish(rng: np.random.Generator, decor: np.random.Generator) -> Finish:
    def photo(d: np.random.Generator) -> Finish:
        if d.random() < 0.6:  # a brick wall
            return _photo_surface(d, "brick", _color(d, (0.0, 0.1), (0.0, 0.5), (0.7, 1.0)), 0.05, float(d.uniform(0.5, 0.9)))
        return _photo_surface(d, str(d.choice(COLOUR_PHOTOS)), (0.9, 0.9, 0.9), 0.05, float(d.uniform(0.3, 0.6)))  # photo wallpaper

    return _photo_or(_procedural_wall_finish(rng), decor, 0.25, photo)


def _procedural_wall_finish(rng: np.random.Generator) -> Finish:
    a = _color(rng, (0.0, 1.0), (0.0, 0.3), (0.6, 0.95))
    if rng.random() < 0.3:
        return Finish(a, 0.05, 5.0, "stripes", tuple(c * 0.85 for c in a), float(rng.uniform(3, 10)))
    return Finish(a, 0.05, 5.0, "noise", tuple(c * 0.93 for c in a), float(rng.uniform(1, 4)), int(rng.integers(1 << 30)))


def _clutter_finish(rng: np.random.Generator, decor: np.random.Generator) -> Finish:
    # printed boxes and cabinets with pictures
    return _photo_or(_procedural_clutter_finish(rng), decor, 0.2, lambda d: _photo_surface(
        d, str(d.choice(COLOUR_PHOTOS)), (0.9, 0.9, 0.9), 0.2, float(d.uniform(2.0, 6.0))))


def _procedural_clutter_finish(rng: np.random.Generator) -> Finish:
    a = _color(rng, (0.0, 1.0), (0.1, 0.8), (0.15, 0.9))
    return Finish(a, float(rng.uniform(0.0, 0.5)), float(rng.uniform(5, 50)), str(rng.choice(["plain", "noise", "stripes"])), tuple(c * 0.7 for c in a), float(rng.uniform(3, 20)), int(rng.integers(1 << 30)))


def _room(rng: np.random.Generator) -> tuple[list[SceneBox], float, np.ndarray, np.ndarray]:
    """The boxes of a room with a table; returns (boxes, table top height, table centre, table half sizes).

    Its photographs come from ``side_stream(rng)``; everything else from ``rng``.
    """
    decor = side_stream(rng)
    boxes: list[SceneBox] = []
    height = float(rng.uniform(0.45, 0.8))  # coffee table .. desk .. dining table
    half = np.array([rng.uniform(0.4, 0.9), rng.uniform(0.3, 0.5)])
    thickness = rng.uniform(0.02, 0.05)
    table = _table_finish(rng, decor)
    boxes.append(_axis_box([-half[0], -half[1], height - thickness], [half[0], half[1], height], table, rng))
    leg = rng.uniform(0.03, 0.06)
    legs = _wood(rng) if rng.random() < 0.5 else Finish(_color(rng, (0, 1), (0, 0.2), (0.05, 0.6)), 0.6, 50.0)
    inset = rng.uniform(0.02, 0.1)
    for sx in (-1, 1):
        for sy in (-1, 1):
            cx, cy = sx * (half[0] - inset - leg / 2), sy * (half[1] - inset - leg / 2)
            boxes.append(_axis_box([cx - leg / 2, cy - leg / 2, 0.0], [cx + leg / 2, cy + leg / 2, height - thickness + 0.001], legs, rng))

    floor = _floor_finish(rng, decor)
    boxes.append(_axis_box([-8.0, -8.0, -0.05], [8.0, 8.0, 0.0], floor, rng))
    wall_height = 2.8
    wall = _wall_finish(rng, decor)
    distances = rng.uniform(1.6, 3.2, size=4) + np.array([half[0], half[1], half[0], half[1]])
    x0, y0, x1, y1 = -distances[0], -distances[1], distances[2], distances[3]
    boxes.append(_axis_box([x0 - 0.1, y0 - 0.1, 0.0], [x0, y1 + 0.1, wall_height], wall, rng))
    boxes.append(_axis_box([x1, y0 - 0.1, 0.0], [x1 + 0.1, y1 + 0.1, wall_height], wall, rng))
    boxes.append(_axis_box([x0 - 0.1, y0 - 0.1, 0.0], [x1 + 0.1, y0, wall_height], wall, rng))
    boxes.append(_axis_box([x0 - 0.1, y1, 0.0], [x1 + 0.1, y1 + 0.1, wall_height], wall, rng))
    boxes.append(_axis_box([x0, y0, wall_height], [x1, y1, wall_height + 0.1], Finish((0.8, 0.8, 0.8), 0.0, 1.0), rng))

    # floor clutter along the walls: cabinets, bins, boxes
    for _ in range(int(rng.integers(1, 6))):
        size = rng.uniform([0.2, 0.2, 0.2], [0.9, 0.6, 1.2])
        side = int(rng.integers(4))
        along = rng.uniform(0.2, 0.8)
        if side in (0, 1):
            x = x0 + size[1] / 2 + 0.01 if side == 0 else x1 - size[1] / 2 - 0.01
            y = y0 + along * (y1 - y0)
            lo, hi = [x - size[1] / 2, y - size[0] / 2, 0.0], [x + size[1] / 2, y + size[0] / 2, size[2]]
        else:
            y = y0 + size[1] / 2 + 0.01 if side == 2 else y1 - size[1] / 2 - 0.01
            x = x0 + along * (x1 - x0)
            lo, hi = [x - size[0] / 2, y - size[1] / 2, 0.0], [x + size[0] / 2, y + size[1] / 2, size[2]]
        boxes.append(_axis_box(lo, hi, _clutter_finish(rng, decor), rng))
    # a chair at one side of the table
    if rng.random() < 0.6:
        side = rng.choice([-1.0, 1.0])
        seat_h = height - rng.uniform(0.25, 0.32)
        cy = side * (half[1] + rng.uniform(0.05, 0.25))
        cx = rng.uniform(-half[0] * 0.6, half[0] * 0.6)
        chair = _wood(rng) if rng.random() < 0.5 else _clutter_finish(rng, decor)
        s = rng.uniform(0.2, 0.24)
        boxes.append(_axis_box([cx - s, cy - s, seat_h - 0.04], [cx + s, cy + s, seat_h], chair, rng))
        back_y = cy + side * s
        boxes.append(_axis_box([cx - s, back_y - 0.02, seat_h], [cx + s, back_y + 0.02, seat_h + rng.uniform(0.35, 0.5)], chair, rng))
        for lx in (-1, 1):
            for ly in (-1, 1):
                px, py = cx + lx * (s - 0.02), cy + ly * (s - 0.02)
                boxes.append(_axis_box([px - 0.018, py - 0.018, 0.0], [px + 0.018, py + 0.018, seat_h - 0.039], chair, rng))
    # a few items standing at the table's far corners (real clutter the placement must avoid)
    for _ in range(int(rng.integers(0, 3))):
        size = rng.uniform([0.06, 0.06, 0.04], [0.25, 0.2, 0.3])
        corner = rng.choice([-1.0, 1.0], size=2)
        c = corner * (half - size[:2] / 2 - rng.uniform(0.01, 0.05, size=2))
        boxes.append(_axis_box([c[0] - size[0] / 2, c[1] - size[1] / 2, height], [c[0] + size[0] / 2, c[1] + size[1] / 2, height + size[2]], _clutter_finish(rng, decor), rng))
    # posters and framed pictures on the walls (the photo's aspect, its top-left corner at the frame's)
    for _ in range(int(decor.integers(0, 4))):
        photo = str(decor.choice(COLOUR_PHOTOS))
        rows, cols = photo_linear(photo, SCENE_PHOTO_PX).shape[:2]
        aspect = rows / cols
        poster_w = float(decor.uniform(0.35, 1.2))
        poster_h = poster_w * aspect
        finish = Finish((0.9, 0.9, 0.9), float(decor.uniform(0.05, 0.6)), 40.0, "photo", (0.0, 0.0, 0.0), 1.0 / poster_w, 0,
                        photo=photo, photo_size=SCENE_PHOTO_PX)
        side = int(decor.integers(4))
        z = float(decor.uniform(0.9, 2.6 - poster_h))  # poster_h <= 1.2
        along = float(decor.uniform(0.15, 0.85))
        if side in (0, 1):
            x = x0 + 0.006 if side == 0 else x1 - 0.006
            y = y0 + along * (y1 - y0)
            lo, hi = [x - 0.006, y - poster_w / 2, z], [x + 0.006, y + poster_w / 2, z + poster_h]
        else:
            y = y0 + 0.006 if side == 2 else y1 - 0.006
            x = x0 + along * (x1 - x0)
            lo, hi = [x - poster_w / 2, y - 0.006, z], [x + poster_w / 2, y + 0.006, z + poster_h]
        extents = np.subtract(hi, lo)
        # photo textures use the box frame with y and z swapped (``render_boxes``): the corner at (0, 0)
        boxes.append(SceneBox((np.add(lo, hi)) / 2, np.eye(3), extents, finish, np.array([extents[0] / 2, -extents[2] / 2, extents[1] / 2])))
    return boxes, height, np.zeros(2), half


def hand_held_camera(
    rng: np.random.Generator, look_at: np.ndarray, *, distance_m: tuple[float, float] = (0.55, 1.25),
    elevation_deg: tuple[float, float] = (30.0, 70.0), roll_deg: float = 6.0,
) -> np.ndarray:
    """A 4x4 camera-to-world pose (OpenCV axes) a person would take of ``look_at`` on a table.

    The camera stands at a random azimuth, ``distance_m`` away, looking down at ``elevation_deg``
    with a small roll, aimed near (not exactly at) the point.
    """
    azimuth = rng.uniform(0, 2 * np.pi)
    elevation = np.radians(rng.uniform(*elevation_deg))
    distance = rng.uniform(*distance_m)
    offset = distance * np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    eye = look_at + offset
    target = look_at + rng.normal(0.0, 0.03, size=3) * [1, 1, 0]
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, WORLD_UP)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    roll = rotation_from_axis_angle(forward, np.radians(rng.uniform(-roll_deg, roll_deg)))
    pose = np.eye(4)
    pose[:3, :3] = roll @ np.stack([right, down, forward], axis=1)
    pose[:3, 3] = eye
    return pose


def _lights(rng: np.random.Generator, table_top_z: float) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
    """1-4 ceiling or window lights above the table (world frame) and the ambient colour."""
    count = int(rng.integers(1, 5))
    tints = [np.array([1.0, 0.86, 0.7]), np.array([1.0, 0.95, 0.9]), np.array([0.88, 0.93, 1.0])]
    total = rng.uniform(0.7, 1.1)
    weights = rng.dirichlet(np.ones(count) * 2.0)
    lights = []
    for weight in weights:
        if rng.random() < 0.25:  # light from a window: lower, to one side (inside the room)
            azimuth = rng.uniform(0, 2 * np.pi)
            elevation = np.radians(rng.uniform(35, 60))
            position = 1.5 * np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
            position[2] += table_top_z
        else:
            position = np.array([rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(2.1, 2.7)])
        lights.append((position, total * weight * tints[int(rng.integers(len(tints)))]))
    ambient = rng.uniform(0.12, 0.3) * tints[int(rng.integers(len(tints)))]
    return lights, ambient


BOX_TILE_M = 1.0
"""Box faces are meshed as grids of cells at most this wide. Two triangles per face would do,
but the room's floor, walls and ceiling are metres wide, and an open3d (Embree) scene of such
large overlapping triangles makes every ray test most of them: tiles halve the time per ray."""


def box_surface(extents: np.ndarray, tile_m: float = BOX_TILE_M) -> tuple[np.ndarray, np.ndarray]:
    """The surface of a box centred at the origin: (V, 3) vertices and (F, 3) uint32 triangles.

    Each face is a grid of cells no wider than ``tile_m`` along either side.
    """
    extents = np.asarray(extents, dtype=np.float64)
    half = extents / 2.0
    vertices, triangles, count = [], [], 0
    for axis in range(3):
        u, v = [k for k in range(3) if k != axis]
        nu, nv = (max(1, int(np.ceil(extents[k] / tile_m - 1e-9))) for k in (u, v))
        grid_u, grid_v = np.meshgrid(np.linspace(-half[u], half[u], nu + 1), np.linspace(-half[v], half[v], nv + 1), indexing="ij")
        corner = (np.arange(nu)[:, None] * (nv + 1) + np.arange(nv)[None, :]).ravel()
        cells = np.concatenate([np.stack([corner, corner + nv + 1, corner + nv + 2], axis=1), np.stack([corner, corner + nv + 2, corner + 1], axis=1)])
        for side in (-1.0, 1.0):
            face = np.zeros((grid_u.size, 3))
            face[:, u], face[:, v], face[:, axis] = grid_u.ravel(), grid_v.ravel(), side * half[axis]
            vertices.append(face)
            outward = (side > 0) == (axis != 1)  # the cells wind around u x v, which is -y for axis 1
            triangles.append((cells if outward else cells[:, ::-1]) + count)
            count += len(face)
    return np.concatenate(vertices), np.concatenate(triangles).astype(np.uint32)


def render_boxes(boxes: list[SceneBox] | tuple[SceneBox, ...], camera_to_world: np.ndarray, intrinsics: Intrinsics, lighting: Lighting) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raycast scene boxes seen from ``camera_to_world``: (rgb uint8, z-depth, camera-frame normals)."""
    import open3d as o3d

    world_to_camera = np.linalg.inv(camera_to_world)
    scene = new_scene()
    for b in boxes:
        local, faces = box_surface(b.extents)
        world = local @ b.rotation.T + b.center
        cam = world @ world_to_camera[:3, :3].T + world_to_camera[:3, 3]
        scene.add_triangles(o3d.core.Tensor(cam.astype(np.float32)), o3d.core.Tensor(faces))
    rays = pixel_rays(intrinsics)
    result = cast(scene, packed_rays(0.0, rays))
    t_hit = result["t_hit"]
    hit = np.isfinite(t_hit)
    geometry = np.where(hit, result["geometry_ids"].astype(np.int64), -1)
    normals = result["primitive_normals"].astype(np.float64)
    points = np.where(hit, t_hit, 0.0)[:, None] * rays
    normals *= np.where(np.einsum("ij,ij->i", normals, points) > 0, -1.0, 1.0)[:, None]
    linear = np.zeros_like(points)
    index = np.nonzero(hit)[0]
    albedo = np.zeros((len(index), 3))
    specular, shininess = np.zeros(len(index)), np.ones(len(index))
    # np.take for rows: ~4x faster than fancy indexing
    hit_points, hit_normals = np.take(points, index, axis=0), np.take(normals, index, axis=0)
    world_points = hit_points @ camera_to_world[:3, :3].T + camera_to_world[:3, 3]
    hit_geometry = geometry[index]
    order = np.argsort(hit_geometry, kind="stable")
    ordered = hit_geometry[order]
    starts = np.flatnonzero(np.r_[len(ordered) > 0, ordered[1:] != ordered[:-1]])  # np.unique's, without its second sort
    groups = ordered[starts]
    for g, sel in zip(groups, np.split(order, starts[1:])):
        b = boxes[int(g)]
        local = (np.take(world_points, sel, axis=0) - b.center) @ b.rotation
        if b.finish.pattern in PHOTO_PATTERNS:
            # photographs: the box frame with z (up) as the texture's y, which prints upright on
            # walls (``textures.planar_coordinates``)
            box_normals = np.take(hit_normals, sel, axis=0) @ camera_to_world[:3, :3].T @ b.rotation
            albedo[sel] = b.finish.albedo(local[:, [0, 2, 1]] + b.texture_offset, box_normals[:, [0, 2, 1]])
        else:
            # texture frame: the box's longest axis becomes the texture y axis (wood grain along a board)
            longest = int(np.argmax(b.extents))
            order = [k for k in range(3) if k != longest]
            albedo[sel] = b.finish.albedo(np.take(local, [order[0], longest, order[1]], axis=1) + b.texture_offset)
        specular[sel], shininess[sel] = b.finish.specular, b.finish.shininess
    h, w = intrinsics.height, intrinsics.width
    lit = block_visibility(scene, hit_points, hit_normals, lighting, hit.reshape(h, w))
    linear[index] = shade(hit_points, hit_normals, albedo, specular, shininess, lighting, lit)
    depth = np.where(hit, t_hit, 0.0).astype(np.float32).reshape(h, w)
    return srgb_from_linear(linear).reshape(h, w, 3), depth, normals.astype(np.float32).reshape(h, w, 3)


def sample_tabletop(rng: np.random.Generator, *, intrinsics: Intrinsics = CAMERA_INTRINSICS, min_table_fraction: float = 0.15) -> TabletopScene:
    """A random room with a table, lit and seen by a hand-held camera, rendered to RGB-D.

    Camera poses whose view shows less than ``min_table_fraction`` of table (a chair in the way)
    are drawn again (up to 20 times, then the room is redrawn).
    """
    while True:
        boxes, table_top_z, centre, half = _room(rng)
        lights, ambient = _lights(rng, table_top_z)
        for _ in range(20):
            look_at = np.array([*(centre + rng.uniform(-0.3, 0.3, size=2) * half), table_top_z])
            camera_to_world = hand_held_camera(rng, look_at)
            world_to_camera = np.linalg.inv(camera_to_world)
            rotation, translation = world_to_camera[:3, :3], world_to_camera[:3, 3]
            lighting = Lighting(tuple(Light(p, c) for p, c in lights), ambient, WORLD_UP).transformed(rotation, translation)
            rgb, depth, normals = render_boxes(boxes, camera_to_world, intrinsics, lighting)
            up = rotation @ WORLD_UP
            plane = np.array([*up, -float(up @ (rotation @ look_at + translation))])
            points = pixel_rays(intrinsics) * depth.reshape(-1, 1)
            on_table = (depth.reshape(-1) > 0) & (np.abs(points @ plane[:3] + plane[3]) < 0.005)
            if on_table.mean() >= min_table_fraction:
                background = Background(rgb, depth, intrinsics, lighting, up, normals=normals, camera_to_world=camera_to_world, name="procedural tabletop")
                return TabletopScene(background, tuple(boxes), table_top_z, plane, look_at)
