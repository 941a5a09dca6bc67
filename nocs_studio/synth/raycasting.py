"""The open3d raycasting calls of the CAMERA engine, and how many threads each may use.

open3d's ``RaycastingScene`` casts rays on all cores by default. Generation runs one worker
process per core, so each worker must cast on its own share of the cores: two workers on two
cores with two threads each spend time switching and spinning instead of casting.
``set_ray_threads`` sets the share once per process; every cast in ``synth`` reads it.
"""

from __future__ import annotations

import numpy as np

_THREADS = 0  # open3d's "automatic": all cores


def set_ray_threads(threads: int) -> None:
    """Threads per raycast in this process (0: open3d's choice, all cores)."""
    global _THREADS
    if threads < 0:
        raise ValueError(f"threads must be >= 0, got {threads}")
    _THREADS = int(threads)


def ray_threads() -> int:
    """The threads per raycast set for this process (0: all cores)."""
    return _THREADS


def new_scene():
    """An empty ``open3d.t.geometry.RaycastingScene`` that builds on this process's share of threads."""
    import open3d as o3d

    return o3d.t.geometry.RaycastingScene(nthreads=_THREADS)


def packed_rays(origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(N, 6) float32 ``[origin, direction]`` rows, as open3d takes them (origins may be (3,))."""
    directions = np.asarray(directions)
    rays = np.empty((len(directions), 6), dtype=np.float32)
    rays[:, :3] = origins
    rays[:, 3:] = directions
    return rays


def cast(scene, rays: np.ndarray) -> dict[str, np.ndarray]:
    """First hits of (N, 6) float32 rays: ``t_hit``, ``geometry_ids``, ``primitive_ids``,
    ``primitive_uvs``, ``primitive_normals`` as numpy arrays (``t_hit`` is inf for a miss)."""
    import open3d as o3d

    result = scene.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=_THREADS)
    return {key: value.numpy() for key, value in result.items()}


def occluded(scene, rays: np.ndarray, *, tfar: float = np.inf) -> np.ndarray:
    """(N,) bool: whether each of (N, 6) float32 rays hits anything with 0 < t < ``tfar``."""
    import open3d as o3d

    if len(rays) == 0:
        return np.zeros(0, dtype=bool)
    return scene.test_occlusions(o3d.core.Tensor.from_numpy(rays), tnear=0.0, tfar=tfar, nthreads=_THREADS).numpy().astype(bool)
