"""Real RGB-D frames as backgrounds: the paper's setting (synthetic objects on real tables).

A background folder is anything ``nocs_studio.io.sources.open_source`` opens, as ``view`` and
``predict`` do: NOCS data (REAL275 scenes, our own ``--sequence`` output) or an RGB-D folder
(``color/`` + ``depth/`` with matching names, or ``<name>_color.png`` + ``<name>_depth.png``;
uint16 millimetres, 0 = no depth; with ``intrinsics.json`` or ``intrinsics.txt``), such as
the captures of a RealSense or a Kinect. Frames of the room without any of the six categories
are the best backgrounds: whatever they show trains the background class.

Frames are resampled to the dataset's camera (a pure change of intrinsics is a homography, and
leaves z-depth unchanged), so written frames agree with the CAMERA camera the reader assumes.
Gravity comes from the largest plane facing the camera from below, and one light is put above
it (the real lighting is unknown), so inserted objects are shaded and cast shadows plausibly.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry import Intrinsics, backproject_image
from .background import Background, normals_from_depth
from .shading import Light, Lighting


class RealBackgroundFolder:
    """The RGB-D frames of a background folder (see the module docstring), loaded on demand.

    Raises (on construction):
        DataError: the folder is missing or unreadable, or holds no RGB-D frames (one line
            naming what was expected).
    """

    def __init__(self, folder: str | os.PathLike):
        from ..io.sources import open_source

        self.root = Path(folder)
        if self.root.exists() and not self.root.is_dir():
            raise DataError(self.root, "is not a folder (give a folder of RGB-D frames or NOCS data)")
        try:
            self._source = open_source(self.root)
        except OSError as exc:
            raise DataError(self.root, f"cannot read background folder ({exc.strerror or exc})") from None

    def __len__(self) -> int:
        return len(self._source)

    def name(self, index: int) -> str:
        """The frame's name (for messages and provenance)."""
        return self._source.frame_ids[index]

    def frame(self, index: int) -> tuple[np.ndarray, np.ndarray, Intrinsics]:
        """(rgb uint8, depth float32 metres, intrinsics) of frame ``index``.

        Raises:
            DataError: naming the file, for an unreadable or mis-sized image.
        """
        frame = self._source.load(index)
        return frame.rgb, frame.depth_m, frame.intrinsics

    def background(self, index: int, intrinsics: Intrinsics) -> Background:
        """Frame ``index`` as a ``Background`` seen by ``intrinsics`` (resampled, gravity and a light estimated)."""
        rgb, depth, source = self.frame(index)
        return real_background(rgb, depth, source, intrinsics, name=f"{self.root}:{self.name(index)}")


def resample_rgbd(rgb: np.ndarray, depth_m: np.ndarray, source: Intrinsics, target: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """An RGB-D image re-rendered for another pinhole camera at the same place (outside the view: 0)."""
    import cv2

    if source == target:
        return rgb, depth_m
    target_to_source = source.matrix @ np.linalg.inv(target.matrix)
    size = (target.width, target.height)
    flags = cv2.WARP_INVERSE_MAP
    rgb_out = cv2.warpPerspective(rgb, target_to_source, size, flags=cv2.INTER_LINEAR | flags, borderMode=cv2.BORDER_CONSTANT)
    # nearest: interpolating depth across an object's silhouette would invent surfaces
    depth_out = cv2.warpPerspective(depth_m.astype(np.float32), target_to_source, size, flags=cv2.INTER_NEAREST | flags, borderMode=cv2.BORDER_CONSTANT)
    return rgb_out, depth_out


def estimate_up(depth_m: np.ndarray, intrinsics: Intrinsics, *, stride: int = 4, seed: int = 0) -> np.ndarray:
    """(3,) gravity-up in the camera frame: the normal of the largest plane seen from above.

    Planes are segmented (open3d RANSAC) one after another; the largest whose camera-facing
    normal points up in the image (a table or floor below the camera) wins. Without one, a
    camera looking straight down (a bin or a table from above, as grasping rigs see it) is
    assumed when one plane holds a fifth of the points: its camera-facing normal. Otherwise
    the camera is assumed upright: (0, -1, 0).
    """
    import open3d as o3d

    points = backproject_image(depth_m, intrinsics)[::stride, ::stride].reshape(-1, 3)
    points = points[points[:, 2] > 0]
    best, best_count = np.array([0.0, -1.0, 0.0]), 0
    largest, largest_count, total = best, 0, len(points)
    for _ in range(3):
        if len(points) < 100:
            break
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        o3d.utility.random.seed(seed)
        model, inliers = cloud.segment_plane(0.01, 3, 300)
        normal = np.asarray(model[:3], dtype=np.float64)
        normal /= np.linalg.norm(normal)
        centre = points[inliers].mean(axis=0)
        if normal @ -centre < 0:  # face the camera
            normal = -normal
        if normal[1] < -0.3 and len(inliers) > best_count:
            best, best_count = normal, len(inliers)
        if len(inliers) > largest_count:
            largest, largest_count = normal, len(inliers)
        keep = np.ones(len(points), dtype=bool)
        keep[np.asarray(inliers, dtype=np.int64)] = False
        points = points[keep]
    if best_count == 0 and largest_count >= 0.2 * total:
        return largest
    return best


def smooth_depth(depth_m: np.ndarray, *, sigma_px: float = 2.5) -> np.ndarray:
    """A sensor depth smoothed for normals: a 5x5 median (speckle), then a Gaussian over the pixels
    with depth only (holes neither spread nor pull the depth towards 0); 0 stays where depth was 0.

    Whole-millimetre depth steps tilt central-difference normals by tens of degrees at half a
    metre; the Gaussian averages the steps away, so a table's normals agree with its plane.
    """
    import cv2

    depth = np.asarray(depth_m, dtype=np.float32)
    valid = (depth > 0).astype(np.float32)
    median = cv2.medianBlur(depth, 5) * valid
    weight = cv2.GaussianBlur(valid, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT)
    blurred = cv2.GaussianBlur(median, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT)
    return np.where(valid > 0, blurred / np.maximum(weight, 1e-6), 0.0).astype(np.float32)


def real_background(rgb: np.ndarray, depth_m: np.ndarray, source: Intrinsics, target: Intrinsics, *, name: str = "") -> Background:
    """A real RGB-D frame as a ``Background`` for the camera ``target``.

    Normals come from a smoothed depth (``smooth_depth``: sensor noise would scatter them); the light is
    1.5 m above the middle of the view's depth along the estimated up, slightly behind the camera.
    """
    rgb, depth = resample_rgbd(rgb, depth_m, source, target)
    up = estimate_up(depth, target)
    normals = normals_from_depth(smooth_depth(depth), target)
    valid = depth > 0
    centre = backproject_image(depth, target)[valid].mean(axis=0) if valid.any() else np.array([0.0, 0.0, 1.0])
    position = centre + 1.5 * up + np.array([0.0, 0.0, -0.3])
    lighting = Lighting((Light(position, np.array([0.85, 0.83, 0.8])),), np.array([0.25, 0.25, 0.25]), up)
    return Background(rgb, depth, target, lighting, up, normals=normals, name=name, measured=True)


@lru_cache(maxsize=2)
def open_background_folder(folder: str) -> RealBackgroundFolder:
    """A cached ``RealBackgroundFolder`` (each worker process opens it once)."""
    return RealBackgroundFolder(folder)
