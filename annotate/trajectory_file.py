"""The project's camera trajectory: saved once reconstructed, so labels keep their world frame.

Object poses are stored in the world frame of the trajectory they were made against. Tracking is
not bit-for-bit repeatable (multi-threaded open3d), so a project keeps the trajectory it used in
``trajectory.json`` (written atomically) and later sessions fuse with it instead of tracking again.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nocs_studio.errors import DataError
from nocs_studio.frames import Sequence
from nocs_studio.io.atomic import atomic_write_text

from .reconstruct import Reconstruction

TRAJECTORY_FILE = "trajectory.json"
TRAJECTORY_VERSION = 1


@dataclass(frozen=True)
class SavedTrajectory:
    """A trajectory read back from a project.

    Attributes:
        frame_ids: the frames, in order.
        camera_to_world: (N, 4, 4) camera poses.
        pose_source: ``"sequence"`` or ``"odometry"``.
        fitness: (N,) per-frame tracking fitness.
        tracked: (N,) whether each pose was tracked (else predicted).
        warnings: the tracking warnings.
        plane: ``(normal (3,), offset)`` of the support plane, or None.
    """

    frame_ids: tuple[str, ...]
    camera_to_world: np.ndarray
    pose_source: str
    fitness: np.ndarray
    tracked: np.ndarray
    warnings: tuple[str, ...]
    plane: tuple[np.ndarray, float] | None


def save_trajectory(project_dir: str | os.PathLike, sequence: Sequence, reconstruction: Reconstruction) -> Path:
    """Write the reconstruction's trajectory (and plane) into the project; returns the file."""
    if len(sequence) != len(reconstruction.camera_to_world):
        raise ValueError(f"{len(sequence)} frames but {len(reconstruction.camera_to_world)} poses")
    plane = reconstruction.plane
    data = {
        "version": TRAJECTORY_VERSION,
        "frame_ids": list(sequence.frame_ids),
        "camera_to_world": reconstruction.camera_to_world.tolist(),
        "pose_source": reconstruction.pose_source,
        "fitness": reconstruction.quality.fitness.tolist(),
        "tracked": reconstruction.quality.tracked.tolist(),
        "warnings": list(reconstruction.quality.warnings),
        "plane": None if plane is None else {"normal": plane.normal.tolist(), "offset": plane.offset},
    }
    path = Path(project_dir) / TRAJECTORY_FILE
    atomic_write_text(path, json.dumps(data))
    return path


def load_trajectory(project_dir: str | os.PathLike) -> SavedTrajectory | None:
    """The project's saved trajectory, or None when it has none.

    Raises:
        DataError: the file is unreadable or inconsistent.
    """
    path = Path(project_dir) / TRAJECTORY_FILE
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        version = data["version"]
        frame_ids = tuple(str(f) for f in data["frame_ids"])
        poses = np.asarray(data["camera_to_world"], dtype=np.float64)
        fitness = np.asarray(data["fitness"], dtype=np.float64)
        tracked = np.asarray(data["tracked"], dtype=bool)
        plane = data["plane"]
        plane = None if plane is None else (np.asarray(plane["normal"], dtype=np.float64), float(plane["offset"]))
        source, warnings = str(data["pose_source"]), tuple(str(w) for w in data["warnings"])
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
        raise DataError(path, f"unreadable trajectory ({type(error).__name__}: {error})") from error
    if version > TRAJECTORY_VERSION:
        raise DataError(path, f"trajectory version {version} is newer than this tool's ({TRAJECTORY_VERSION})",
                        field="version")
    count = len(frame_ids)
    if poses.shape != (count, 4, 4) or fitness.shape != (count,) or tracked.shape != (count,):
        raise DataError(path, f"{count} frame ids but poses of shape {poses.shape}", field="camera_to_world")
    if not np.all(np.isfinite(poses)):
        raise DataError(path, "non-finite camera pose", field="camera_to_world")
    return SavedTrajectory(frame_ids, poses, source, fitness, tracked, warnings, plane)


def with_saved_trajectory(sequence: Sequence, saved: SavedTrajectory, *, path: str | os.PathLike = "") -> Sequence:
    """The sequence with the saved camera poses attached (so ``reconstruct`` fuses instead of tracking).

    Raises:
        DataError: the saved trajectory is for other frames.
    """
    if tuple(sequence.frame_ids) != saved.frame_ids:
        raise DataError(path or TRAJECTORY_FILE, f"the trajectory is for {len(saved.frame_ids)} other frames "
                        f"(first {saved.frame_ids[:1]}), not this sequence's {len(sequence)} "
                        f"(first {sequence.frame_ids[:1]})")
    return Sequence(list(sequence.frame_ids), sequence.__getitem__, camera_to_world=saved.camera_to_world)
