"""A synthetic hand-held RGB-D scan of boxes on a table, with known camera poses and boxes.

Stands in for the CAMERA engine's sequences in the engine's tests and benchmarks: a table with
upright boxes (known centre, yaw and size) raycast with open3d along a known orbit, depth with the
project's sensor noise model (``nocs_studio.synth.sensor_noise``). The world frame is y up with the
table top at y = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nocs_studio.frames import Frame, Sequence
from nocs_studio.geometry import CAMERA_INTRINSICS, Intrinsics, make_transform, rotation_about_y

TABLE_HALF_EXTENTS = (0.6, 0.45)
"""Half the table top's size along world x and z (metres)."""


@dataclass(frozen=True)
class SimBox:
    """An upright box standing on the table.

    Attributes:
        center: (3,) world centre of the box.
        yaw: rotation about world y (radians) of the box's x/z axes.
        size_m: (3,) extents along the box's own x, y (up), z.
    """

    center: np.ndarray
    yaw: float
    size_m: np.ndarray

    @property
    def world_pose(self) -> np.ndarray:
        """4x4 box-to-world transform."""
        return make_transform(rotation_about_y(self.yaw), self.center)


@dataclass(frozen=True)
class SimScan:
    """A simulated scan and its ground truth.

    Attributes:
        sequence: the frames (``camera_to_world`` set only when the scan was made ``with_poses``).
        camera_to_world: (N, 4, 4) the true camera poses.
        boxes: the boxes on the table.
        up: (3,) the true world up direction (gravity is ``-up``).
    """

    sequence: Sequence
    camera_to_world: np.ndarray
    boxes: tuple[SimBox, ...]
    up: np.ndarray


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 1.0, 0.0])) -> np.ndarray:
    """OpenCV camera-to-world pose (x right, y down, z forward) at ``eye`` looking at ``target``."""
    forward = target - eye
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, up)
    right = right / np.linalg.norm(right)
    down = np.cross(forward, right)
    return make_transform(np.stack([right, down, forward], axis=1), eye)


def orbit_trajectory(
    frames: int, *, radius: float = 0.8, height: float = 0.55, step_deg: float = 2.0, seed: int = 0
) -> np.ndarray:
    """(frames, 4, 4) camera poses on a wobbly arc around the table centre, looking at it.

    ``step_deg`` of azimuth per frame (2 degrees: about 3 cm of motion, a brisk hand-held pace).
    """
    rng = np.random.default_rng(seed)
    azimuth = np.radians(step_deg * np.arange(frames)) + rng.uniform(0, 2 * np.pi)
    phase = rng.uniform(0, 2 * np.pi, size=3)
    s = np.radians(step_deg * np.arange(frames)) * 3.0  # wobble periods tied to the distance travelled
    poses = []
    for a, si in zip(azimuth, s):
        r = radius * (1 + 0.08 * np.sin(2 * si + phase[0]))
        eye = np.array([r * np.cos(a), height * (1 + 0.1 * np.sin(3 * si + phase[1])), r * np.sin(a)])
        target = np.array([0.05 * np.sin(si + phase[2]), 0.04, 0.05 * np.cos(si + phase[2])])
        poses.append(look_at(eye, target))
    return np.stack(poses)


def random_boxes(count: int, rng: np.random.Generator) -> tuple[SimBox, ...]:
    """``count`` upright boxes of 4-20 cm placed on the table without overlapping."""
    boxes: list[SimBox] = []
    while len(boxes) < count:
        size = np.array([rng.uniform(0.05, 0.2), rng.uniform(0.05, 0.2), rng.uniform(0.05, 0.15)])
        xz = rng.uniform(-0.3, 0.3, size=2)
        radius = np.linalg.norm(size[[0, 2]]) / 2
        if any(np.linalg.norm(xz - b.center[[0, 2]]) < radius + np.linalg.norm(b.size_m[[0, 2]]) / 2 + 0.03
               for b in boxes):
            continue
        boxes.append(SimBox(np.array([xz[0], size[1] / 2, xz[1]]), float(rng.uniform(0, np.pi)), size))
    return tuple(boxes)


def _box_mesh(size: np.ndarray, pose: np.ndarray):
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh.create_box(*size)
    mesh.translate(-np.asarray(size) / 2)
    mesh.transform(pose)
    return o3d.t.geometry.TriangleMesh.from_legacy(mesh)


def _render(
    scene, colors: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics
) -> tuple[np.ndarray, np.ndarray]:
    """(rgb uint8, clean depth float32 metres) from the raycast scene."""
    import open3d as o3d

    v, u = np.mgrid[0:intrinsics.height, 0:intrinsics.width]
    directions = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy,
                           np.ones(u.shape)], axis=-1)  # z = 1: the hit distance is the z depth
    world_dirs = directions @ camera_to_world[:3, :3].T
    origins = np.broadcast_to(camera_to_world[:3, 3], world_dirs.shape)
    rays = o3d.core.Tensor(np.concatenate([origins, world_dirs], axis=-1).astype(np.float32))
    hit = scene.cast_rays(rays)
    depth = hit["t_hit"].numpy()
    ids = hit["geometry_ids"].numpy()
    normals = hit["primitive_normals"].numpy()
    valid = np.isfinite(depth)
    points = origins + world_dirs * np.where(valid, depth, 0)[..., None]
    # a procedural texture in world coordinates, so that colour is stable across views
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    pattern = 0.5 + 0.5 * np.sin(23 * x + 7 * y) * np.sin(19 * z - 11 * y)
    light = np.array([0.3, 0.9, 0.2]) / np.linalg.norm([0.3, 0.9, 0.2])
    shade = 0.35 + 0.65 * np.abs(normals @ light)
    base = colors[np.where(valid, ids, 0)]
    rgb = base * (0.55 + 0.45 * pattern)[..., None] * shade[..., None]
    rgb = np.where(valid[..., None], rgb, 0.0)
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8), np.where(valid, depth, 0).astype(np.float32)


def simulate_tabletop_scan(
    *,
    frames: int = 60,
    boxes: int = 5,
    intrinsics: Intrinsics = CAMERA_INTRINSICS,
    noise: bool = True,
    with_poses: bool = False,
    missing_depth_frames: tuple[int, ...] = (),
    seed: int = 0,
) -> SimScan:
    """Render a scan of ``boxes`` boxes on a table along an orbit (frames rendered when loaded).

    Args:
        frames: number of frames.
        boxes: number of boxes on the table.
        intrinsics: the camera.
        noise: apply the sensor depth noise model (and a little colour noise).
        with_poses: give the sequence its camera poses (else they are withheld, as in a raw scan).
        missing_depth_frames: frames whose depth is all zero (a sensor drop-out).
        seed: the random stream of the layout and the noise.
    """
    import open3d as o3d

    from nocs_studio.synth.sensor_noise import noisy_depth

    rng = np.random.default_rng(seed)
    layout = random_boxes(boxes, rng)
    scene = o3d.t.geometry.RaycastingScene()
    half_x, half_z = TABLE_HALF_EXTENTS
    table = _box_mesh(np.array([2 * half_x, 0.04, 2 * half_z]), make_transform(np.eye(3), [0, -0.02, 0]))
    floor = _box_mesh(np.array([6.0, 0.02, 6.0]), make_transform(np.eye(3), [0, -0.76, 0]))
    colors = [np.array([0.75, 0.6, 0.45]), np.array([0.5, 0.5, 0.55])]
    scene.add_triangles(table)
    scene.add_triangles(floor)
    for box in layout:
        scene.add_triangles(_box_mesh(box.size_m, box.world_pose))
        colors.append(rng.uniform(0.25, 0.95, size=3))
    colors = np.stack(colors + [np.zeros(3)])
    trajectory = orbit_trajectory(frames, seed=seed)
    frame_seeds = rng.integers(0, 2**31, size=frames)

    def load(index: int) -> Frame:
        rgb, depth = _render(scene, colors, trajectory[index], intrinsics)
        frame_rng = np.random.default_rng(frame_seeds[index])
        if noise:
            depth = noisy_depth(depth, frame_rng)
            rgb = np.clip(rgb + frame_rng.normal(0, 2.0, rgb.shape), 0, 255).astype(np.uint8)
        if index in missing_depth_frames:
            depth = np.zeros_like(depth)
        return Frame(rgb, depth, intrinsics, f"sim/{index:04d}")

    sequence = Sequence([f"sim/{i:04d}" for i in range(frames)], load,
                        camera_to_world=trajectory if with_poses else None)
    return SimScan(sequence, trajectory, layout, np.array([0.0, 1.0, 0.0]))
