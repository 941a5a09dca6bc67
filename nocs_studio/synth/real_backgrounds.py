"""Real RGB-D frames as backgrounds: the paper's setting (synthetic objects on real tables).

A background folder is either NOCS data that ``open_nocs_dataset`` reads (REAL275 scenes, our
own ``--sequence`` output) or a plain RGB-D folder: ``<name>_color.png`` + ``<name>_depth.png``
(uint16 millimetres, 0 = no depth) with ``intrinsics.json`` (``{"fx", "fy", "cx", "cy"}`` or
``{"K": 3x3}``) or ``intrinsics.txt`` (``fx fy cx cy``), as the viewer's RGB-D folders.

Frames are resampled to the dataset's camera (a pure change of intrinsics is a homography, and
leaves z-depth unchanged), so written frames agree with the CAMERA camera the reader assumes.
Gravity comes from the largest plane facing the camera from below, and one light is put above
it (the real lighting is unknown), so inserted objects are shaded and cast shadows plausibly.
"""

from __future__ import annotations

import json
import os
import re
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry import Intrinsics, backproject_image
from ..io.nocs_files import read_color, read_depth
from .background import Background, normals_from_depth
from .shading import Light, Lighting

INTRINSICS_NAMES = ("intrinsics.json", "intrinsics.txt")
_COLOR = re.compile(r"^(.+)_color\.png$", re.IGNORECASE)
_EXPECTED = ("expected NAME_color.png + NAME_depth.png (uint16 mm) with intrinsics.json or intrinsics.txt, "
             "or NOCS data (real/<split>/scene_N/)")


def _read_intrinsics(path: Path, width: int, height: int) -> Intrinsics:
    try:
        text = path.read_text(encoding="utf-8")
        if path.suffix == ".json":
            data = json.loads(text)
            if not isinstance(data, dict):
                raise ValueError("expected a JSON object")
            values = (np.asarray(data["K"], float).reshape(-1)[[0, 4, 2, 5]] if "K" in data
                      else np.array([data[k] for k in ("fx", "fy", "cx", "cy")], dtype=float))
        else:
            values = np.array(text.split(), dtype=float)
            values = values[[0, 4, 2, 5]] if values.size == 9 else values
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise DataError(path, f"cannot read intrinsics fx fy cx cy ({type(exc).__name__}: {exc})") from None
    if values.size != 4 or not np.all(np.isfinite(values)) or values[0] <= 0 or values[1] <= 0:
        raise DataError(path, "expected four numbers fx fy cx cy with positive focal lengths (or a 3x3 K)")
    return Intrinsics(float(values[0]), float(values[1]), float(values[2]), float(values[3]), width, height)


class RealBackgroundFolder:
    """The RGB-D frames of a background folder (see the module docstring), loaded on demand.

    Raises (on construction):
        DataError: the folder is missing or unreadable, or holds no RGB-D frames.
    """

    def __init__(self, folder: str | os.PathLike):
        self.root = Path(folder)
        if not self.root.is_dir():
            raise DataError(self.root, "background folder not found" if not self.root.exists() else "is not a folder")
        try:
            names = sorted(entry.name for entry in os.scandir(self.root) if entry.is_file())
        except OSError as exc:
            raise DataError(self.root, f"cannot read background folder ({exc.strerror or exc})") from None
        self._pairs = [(m.group(1), self.root / n, self.root / f"{m.group(1)}_depth.png")
                       for n in names if (m := _COLOR.match(n)) and f"{m.group(1)}_depth.png" in names]
        self._intrinsics_file = next((self.root / n for n in INTRINSICS_NAMES if n in names), None)
        self._dataset = None
        if not self._pairs or self._intrinsics_file is None:
            from ..io.dataset import open_nocs_dataset

            try:
                self._dataset = open_nocs_dataset(self.root)
            except DataError:
                missing = "no intrinsics.json or intrinsics.txt" if self._pairs else "no RGB-D frames"
                raise DataError(self.root, f"{missing} ({_EXPECTED})") from None

    def __len__(self) -> int:
        return len(self._dataset) if self._dataset is not None else len(self._pairs)

    def name(self, index: int) -> str:
        """The frame's name (for messages and provenance)."""
        return self._dataset.frame_ids[index] if self._dataset is not None else self._pairs[index][0]

    def frame(self, index: int) -> tuple[np.ndarray, np.ndarray, Intrinsics]:
        """(rgb uint8, depth float32 metres, intrinsics) of frame ``index``.

        Raises:
            DataError: naming the file, for an unreadable or mis-sized image.
        """
        if self._dataset is not None:
            frame = self._dataset[index]
            return frame.rgb, frame.depth_m, frame.intrinsics
        _, color_path, depth_path = self._pairs[index]
        rgb = read_color(color_path)
        depth = read_depth(depth_path)
        if depth.shape != rgb.shape[:2]:
            raise DataError(depth_path, f"depth is {depth.shape[1]}x{depth.shape[0]}, the colour image {rgb.shape[1]}x{rgb.shape[0]}")
        return rgb, depth, _read_intrinsics(self._intrinsics_file, rgb.shape[1], rgb.shape[0])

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
    normal points up in the image (a table or floor below the camera) wins. Without one, the
    camera is assumed upright: (0, -1, 0).
    """
    import open3d as o3d

    points = backproject_image(depth_m, intrinsics)[::stride, ::stride].reshape(-1, 3)
    points = points[points[:, 2] > 0]
    best, best_count = np.array([0.0, -1.0, 0.0]), 0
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
        keep = np.ones(len(points), dtype=bool)
        keep[np.asarray(inliers, dtype=np.int64)] = False
        points = points[keep]
    return best


def real_background(rgb: np.ndarray, depth_m: np.ndarray, source: Intrinsics, target: Intrinsics, *, name: str = "") -> Background:
    """A real RGB-D frame as a ``Background`` for the camera ``target``.

    Normals come from a median-filtered depth (sensor noise would scatter them); the light is
    1.5 m above the middle of the view's depth along the estimated up, slightly behind the camera.
    """
    import cv2

    rgb, depth = resample_rgbd(rgb, depth_m, source, target)
    up = estimate_up(depth, target)
    smooth = cv2.medianBlur(depth.astype(np.float32), 5)
    normals = normals_from_depth(np.where(depth > 0, smooth, 0.0).astype(np.float32), target)
    valid = depth > 0
    centre = backproject_image(depth, target)[valid].mean(axis=0) if valid.any() else np.array([0.0, 0.0, 1.0])
    position = centre + 1.5 * up + np.array([0.0, 0.0, -0.3])
    lighting = Lighting((Light(position, np.array([0.85, 0.83, 0.8])),), np.array([0.25, 0.25, 0.25]), up)
    return Background(rgb, depth, target, lighting, up, normals=normals, name=name, measured=True)


@lru_cache(maxsize=2)
def open_background_folder(folder: str) -> RealBackgroundFolder:
    """A cached ``RealBackgroundFolder`` (each worker process opens it once)."""
    return RealBackgroundFolder(folder)
