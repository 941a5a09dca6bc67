"""Hand-held camera trajectories around a table: an orbit with smooth wobble and per-frame shake.

A person filming a table walks part of the way around it, holding the camera roughly at the same
height and distance, aiming at the middle of the table, with slow drifts (walking speed, height,
aim, roll) and a small tremor. ``orbit_trajectory`` draws such a path as camera-to-world poses
(OpenCV camera axes: x right, y down, z forward) in a z-up world.
"""

from __future__ import annotations

import numpy as np

from ..geometry import rotation_from_axis_angle

WORLD_UP = np.array([0.0, 0.0, 1.0])


def look_at_pose(eye: np.ndarray, target: np.ndarray, *, roll_rad: float = 0.0) -> np.ndarray:
    """The 4x4 camera-to-world pose of a camera at ``eye`` looking at ``target``, world z up.

    The image's x axis stays horizontal before ``roll_rad`` turns the camera about its viewing
    direction. The view must not be vertical.
    """
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, WORLD_UP)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    pose = np.eye(4)
    pose[:3, :3] = rotation_from_axis_angle(forward, roll_rad) @ np.stack([right, down, forward], axis=1)
    pose[:3, 3] = eye
    return pose


def smooth_wave(rng: np.random.Generator, t: np.ndarray, *, components: int = 3, cycles: tuple[float, float] = (0.4, 2.0)) -> np.ndarray:
    """A smooth random signal in [-1, 1] over ``t`` in [0, 1]: a few sinusoids of random phase.

    Its shape depends on ``t`` only (not on how densely it is sampled), so a longer sequence of
    the same seed follows the same path.
    """
    frequencies = rng.uniform(*cycles, size=components)
    phases = rng.uniform(0.0, 2.0 * np.pi, size=components)
    amplitudes = rng.uniform(0.3, 1.0, size=components)
    wave = (amplitudes[:, None] * np.sin(2.0 * np.pi * frequencies[:, None] * t[None, :] + phases[:, None])).sum(axis=0)
    return wave / amplitudes.sum()


def orbit_trajectory(
    rng: np.random.Generator,
    look_at: np.ndarray,
    *,
    frames: int,
    start_azimuth_rad: float | None = None,
    distance_m: tuple[float, float] = (0.65, 1.0),
    elevation_deg: tuple[float, float] = (30.0, 60.0),
    arc_deg: tuple[float, float] = (90.0, 240.0),
    wobble: float = 1.0,
) -> np.ndarray:
    """(frames, 4, 4) camera-to-world poses of a hand-held orbit around ``look_at`` (world, z up).

    Args:
        rng: the random stream (the path is a pure function of it and the arguments).
        look_at: (3,) the point on the table the camera keeps aiming near.
        frames: number of poses (>= 2).
        start_azimuth_rad: where the walk starts around the point (random when None).
        distance_m: range of the mean distance to ``look_at``.
        elevation_deg: range of the mean viewing angle below the horizon.
        arc_deg: range of how far around the point the walk goes (either direction).
        wobble: scale of the drifts and tremor (0: a perfect circular arc).
    """
    if frames < 2:
        raise ValueError(f"a trajectory needs at least 2 frames, got {frames}")
    look_at = np.asarray(look_at, dtype=np.float64)
    t = np.linspace(0.0, 1.0, frames)
    start = rng.uniform(0.0, 2.0 * np.pi) if start_azimuth_rad is None else float(start_azimuth_rad)
    arc = np.radians(rng.uniform(*arc_deg)) * rng.choice([-1.0, 1.0])
    # uneven walking speed: progress(0) = 0, progress(1) = 1 and it never runs backwards
    harmonics = np.arange(1, 4)
    weights = wobble * rng.uniform(-0.15, 0.15, size=3)
    progress = t + (weights[:, None] * np.sin(2.0 * np.pi * harmonics[:, None] * t) / (2.0 * np.pi * harmonics[:, None])).sum(axis=0)
    azimuth = start + arc * progress
    elevation = np.radians(np.clip(rng.uniform(*elevation_deg) + wobble * 7.0 * smooth_wave(rng, t), 15.0, 80.0))
    distance = rng.uniform(*distance_m) * (1.0 + wobble * 0.1 * smooth_wave(rng, t))
    aim = look_at + wobble * np.stack([0.04 * smooth_wave(rng, t), 0.04 * smooth_wave(rng, t), 0.01 * smooth_wave(rng, t)], axis=1)
    roll = np.radians(wobble * 4.0 * smooth_wave(rng, t))
    # tremor: a few millimetres of position and a fraction of a degree of aim per frame
    shake_eye = wobble * rng.normal(0.0, 0.002, size=(frames, 3))
    shake_aim = wobble * rng.normal(0.0, 0.003, size=(frames, 3))
    offsets = distance[:, None] * np.stack(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)], axis=1
    )
    eyes = look_at + offsets + shake_eye
    return np.stack([look_at_pose(eyes[i], aim[i] + shake_aim[i], roll_rad=float(roll[i])) for i in range(frames)])
