"""A generic RGB-D folder: colour and depth images plus an intrinsics file.

Accepted layouts (frames are paired by name and sorted naturally, ``2`` before ``10``):

- ``color/<name>.png`` (or ``.jpg``) with ``depth/<name>.png``;
- ``<name>_color.png`` (or ``.jpg``) with ``<name>_depth.png`` in one folder.

Depth is a uint16 PNG in millimetres (0 = no depth). The camera comes from ``intrinsics.json``
(``{"fx": .., "fy": .., "cx": .., "cy": ..}``, or ``{"K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]}``)
or ``intrinsics.txt`` (four numbers ``fx fy cx cy`` or the nine of the 3x3 matrix); the image
size is the colour image's. A name with only one of the two images is left out
(``skipped_frames_note`` says which, so that ``view`` and ``predict`` can tell the user).
Optional ``poses.txt``: one camera-to-world 4x4 per frame, 16
numbers per line (row-major) or 4 lines of 4 numbers per frame.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..frames import Frame
from ..geometry import Intrinsics
from .nocs_files import read_color, read_depth

INTRINSICS_NAMES = ("intrinsics.json", "intrinsics.txt")
POSES_NAME = "poses.txt"
_COLOR_SUFFIX = re.compile(r"^(.+)_color\.(png|jpg|jpeg)$", re.IGNORECASE)
_IMAGE = re.compile(r"^(.+)\.(png|jpg|jpeg)$", re.IGNORECASE)


def _natural_key(name: str) -> tuple:
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name))


_DEPTH_SUFFIX = re.compile(r"^(.+)_depth\.png$", re.IGNORECASE)


def _pairs(root: Path) -> tuple[list[tuple[str, Path, Path]], list[str], list[str]]:
    """(name, colour file, depth file) of every frame with both images, naturally sorted; and the
    names that have only a colour image, and only a depth image."""
    if (root / "color").is_dir() and (root / "depth").is_dir():
        colors = {m.group(1): p for p in (root / "color").iterdir() if (m := _IMAGE.match(p.name))}
        depths = {m.group(1): p for p in (root / "depth").iterdir() if (m := _IMAGE.match(p.name))}
    else:
        colors = {m.group(1): p for p in root.iterdir() if (m := _COLOR_SUFFIX.match(p.name))}
        depths = {m.group(1): p for p in root.iterdir() if (m := _DEPTH_SUFFIX.match(p.name))}
    pairs = sorted(((name, colors[name], depths[name]) for name in colors.keys() & depths.keys()),
                   key=lambda pair: _natural_key(pair[0]))
    only_color = sorted(colors.keys() - depths.keys(), key=_natural_key)
    only_depth = sorted(depths.keys() - colors.keys(), key=_natural_key)
    return pairs, only_color, only_depth


def looks_like_rgbd_folder(root: Path) -> bool:
    """Whether ``root`` has an intrinsics file, ``color/`` + ``depth/`` folders or ``*_color`` images."""
    if any((root / name).is_file() for name in INTRINSICS_NAMES):
        return True
    if (root / "color").is_dir() and (root / "depth").is_dir():
        return True
    return any(_COLOR_SUFFIX.match(p.name) for p in root.iterdir()) if root.is_dir() else False


def read_intrinsics_file(path: Path, width: int, height: int) -> Intrinsics:
    """The camera of an ``intrinsics.json`` / ``intrinsics.txt`` for images of ``width`` x ``height``.

    Raises:
        DataError: unreadable file or not the expected numbers.
    """
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(path, f"cannot read intrinsics ({exc})") from None
    try:
        if path.suffix == ".json":
            data = json.loads(text)
            if not isinstance(data, dict):
                raise ValueError("expected a JSON object")
            values = (np.asarray(data["K"], float).reshape(3, 3) if "K" in data
                      else np.array([data[key] for key in ("fx", "fy", "cx", "cy")], dtype=float))
        else:
            values = np.array(text.split(), dtype=float)
    except (ValueError, KeyError, TypeError) as exc:
        raise DataError(path, f"expected fx, fy, cx, cy (or a 3x3 K): {exc}") from None
    values = values.reshape(-1)
    if values.size == 9:
        values = values[[0, 4, 2, 5]]
    if values.size != 4 or not np.all(np.isfinite(values)) or values[0] <= 0 or values[1] <= 0:
        raise DataError(path, "expected four numbers fx fy cx cy (positive focal lengths) or a 3x3 K")
    fx, fy, cx, cy = (float(v) for v in values)
    return Intrinsics(fx, fy, cx, cy, width, height)


def _read_poses(path: Path, count: int) -> np.ndarray:
    try:
        values = np.loadtxt(path, dtype=float, ndmin=2)
    except (OSError, ValueError) as exc:
        raise DataError(path, f"cannot read camera poses ({exc})") from None
    if values.size != count * 16 or not np.all(np.isfinite(values)):
        raise DataError(path, f"expected {count} camera-to-world 4x4 poses ({count * 16} numbers), got {values.size}")
    return values.reshape(count, 4, 4)


class RgbdFolderSource:
    """Frames of a generic RGB-D folder (see the module docstring), loaded lazily.

    Raises (on construction):
        DataError: no frames, no or a bad intrinsics file, bad ``poses.txt``.
    """

    kind = "RGB-D folder"

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self._pairs, self.only_color, self.only_depth = _pairs(self.root)
        if not self._pairs:
            raise DataError(self.root, "no frames: expected color/ + depth/ folders or <name>_color.png "
                            "+ <name>_depth.png files")
        intrinsics_file = next((self.root / n for n in INTRINSICS_NAMES if (self.root / n).is_file()), None)
        if intrinsics_file is None:
            raise DataError(self.root, "missing intrinsics file: an RGB-D folder needs intrinsics.json "
                            "or intrinsics.txt (fx fy cx cy)")
        read_intrinsics_file(intrinsics_file, 0, 0)  # report a bad file at start, not per frame
        self._intrinsics_file = intrinsics_file
        self.frame_ids = [name for name, _, _ in self._pairs]
        poses = self.root / POSES_NAME
        self.camera_to_world = _read_poses(poses, len(self)) if poses.is_file() else None

    def __len__(self) -> int:
        return len(self._pairs)

    def skipped_frames_note(self) -> str | None:
        """A line naming the frames left out for a missing colour or depth image, or None."""
        parts = []
        for names, what in ((self.only_color, "colour but no depth"), (self.only_depth, "depth but no colour")):
            if names:
                shown = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
                parts.append(f"{len(names)} with {what} ({shown})")
        return f"{self.root}: skipped {'; '.join(parts)}" if parts else None

    def color_path(self, index: int) -> Path:
        """The colour image of frame ``index``."""
        return self._pairs[index][1]

    def load(self, index: int) -> Frame:
        """Read frame ``index``.

        Raises:
            DataError: a corrupt image, or depth of another size than the colour image.
        """
        name, color_path, depth_path = self._pairs[index]
        rgb = read_color(color_path)
        depth = read_depth(depth_path)
        if depth.shape != rgb.shape[:2]:
            raise DataError(depth_path, f"depth is {depth.shape[1]}x{depth.shape[0]}, but the colour image "
                            f"is {rgb.shape[1]}x{rgb.shape[0]}")
        intrinsics = read_intrinsics_file(self._intrinsics_file, rgb.shape[1], rgb.shape[0])
        return Frame(rgb=rgb, depth_m=depth, intrinsics=intrinsics, frame_id=name)
