"""Contact sheets of generated frames (RGB | NOCS map | mask | depth), read back through the reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..categories import CLASS_COLORS
from ..io.dataset import open_nocs_dataset
from ..io.nocs_files import read_coord, read_mask, write_color


def _mask_colors(ids: np.ndarray, class_of: dict[int, int]) -> np.ndarray:
    """Instances in their class colour (distractors grey, background black), edges darker."""
    out = np.zeros(ids.shape + (3,), dtype=np.uint8)
    for instance_id, class_id in class_of.items():
        out[ids == instance_id] = CLASS_COLORS.get(class_id, (128, 128, 128))
    edge = np.zeros(ids.shape, dtype=bool)
    edge[:, 1:] |= ids[:, 1:] != ids[:, :-1]
    edge[1:, :] |= ids[1:, :] != ids[:-1, :]
    out[edge] //= 3
    return out


def _depth_colors(depth_m: np.ndarray) -> np.ndarray:
    import cv2

    valid = depth_m > 0
    lo, hi = (np.percentile(depth_m[valid], [1, 99]) if valid.any() else (0.0, 1.0))
    scaled = np.clip((depth_m - lo) / max(hi - lo, 1e-6), 0, 1)
    colored = cv2.applyColorMap((255 * (1 - scaled)).astype(np.uint8), cv2.COLORMAP_TURBO)[:, :, ::-1]
    colored[~valid] = 0
    return colored


def write_preview(split_dir: str | Path, path: str | Path, *, frames: int = 4, tile_width: int = 320) -> Path:
    """Write a contact sheet of ``frames`` frames spread evenly over a generated split folder.

    A title bar names the columns; each row is RGB | NOCS map | mask (class colours) | depth (the
    frame's, i.e. composed), loaded with the project's reader, so the sheet also proves the files
    read back.
    """
    import cv2

    dataset = open_nocs_dataset(split_dir)
    rows = []
    for index in sorted(set(np.linspace(0, len(dataset) - 1, min(frames, len(dataset))).round().astype(int).tolist())):
        frame = dataset[index]
        files = dataset.files(index)
        ids = read_mask(files.mask)
        nocs = read_coord(files.coord)
        nocs_image = np.where((ids != 255)[..., None], np.round(nocs * 255), 0).astype(np.uint8)
        class_of = {inst.instance_id: inst.class_id for inst in frame.gt.instances} if frame.gt else {}
        tiles = [frame.rgb, nocs_image, _mask_colors(np.where(ids == 255, 0, ids), class_of), _depth_colors(frame.depth_m)]
        h, w = frame.rgb.shape[:2]
        size = (tile_width, round(h * tile_width / w))
        rows.append(np.hstack([cv2.resize(t, size, interpolation=cv2.INTER_AREA) for t in tiles]))
    if not rows:
        raise ValueError(f"no frames in {split_dir}")
    path = Path(path)
    write_color(path, np.vstack([_title_bar(tile_width), *rows]))
    return path


COLUMN_TITLES = ("RGB", "NOCS map", "mask (class colours)", "depth")


def _title_bar(tile_width: int, height: int = 24) -> np.ndarray:
    """A white bar with each column's title centred over it."""
    import cv2

    bar = np.full((height, tile_width * len(COLUMN_TITLES), 3), 255, np.uint8)
    for k, title in enumerate(COLUMN_TITLES):
        (w, h), _ = cv2.getTextSize(title, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
        x = k * tile_width + max(0, (tile_width - w) // 2)
        cv2.putText(bar, title, (x, (height + h) // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return bar
