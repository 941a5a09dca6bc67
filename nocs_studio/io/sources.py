"""Where frames come from (``view``, ``predict``): NOCS layouts or a generic RGB-D folder, detected automatically.

A frame source has ``kind``, ``root``, ``frame_ids``, ``camera_to_world`` ((N, 4, 4) or None),
``len()`` and ``load(index) -> Frame`` (which raises ``DataError`` for an unreadable frame, so
that the viewer can mark that frame and play the rest).
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from ..errors import DataError
from ..frames import Frame

from .rgbd_folder import RgbdFolderSource, looks_like_rgbd_folder


class FrameSource(Protocol):
    """What the viewer reads frames from."""

    kind: str
    root: Path
    frame_ids: list[str]
    camera_to_world: np.ndarray | None

    def __len__(self) -> int: ...

    def load(self, index: int) -> Frame: ...

    def skipped_frames_note(self) -> str | None:
        """A line naming frames the source leaves out (a colour image without depth...), or None."""
        ...


class NocsDatasetSource:
    """The public CAMERA / REAL275 layouts (``nocs_studio.io.dataset``), GT poses from ``gts_dir``.

    Without ``gts_dir``, the dataset's own ``gts`` folder is used when there is one (``find_gts_dir``).
    A single frame folder with a ``poses.txt`` (a sequence: ``nocs-studio generate --sequence``)
    gives ``camera_to_world``, so the viewer shows the world frame and the trajectory.
    """

    kind = "NOCS dataset"

    def __init__(self, root: str | Path, *, gts_dir: str | Path | None = None):
        from .dataset import find_gts_dir, open_nocs_dataset

        self.root = Path(root)
        self.dataset = open_nocs_dataset(root, gts_dir=gts_dir if gts_dir is not None else find_gts_dir(self.root))
        self.frame_ids = list(self.dataset.frame_ids)
        folders = self.dataset.folders()
        self.camera_to_world = self.dataset.sequence(folders[0]).camera_to_world if len(folders) == 1 else None

    def __len__(self) -> int:
        return len(self.dataset)

    def load(self, index: int) -> Frame:
        return self.dataset.load_frame(index)

    def skipped_frames_note(self) -> None:
        """None: the NOCS layouts list frames by colour file and report a missing file when it is loaded."""
        return None


def open_source(path: str | Path, *, gts_dir: str | Path | None = None) -> FrameSource:
    """Open ``path`` as the NOCS layout or a generic RGB-D folder (see ``nocs_studio.io.rgbd_folder``).

    A folder with an intrinsics file is an RGB-D folder (unless it holds NOCS labels, ``NNNN_meta.txt``:
    a REAL folder with its own camera); otherwise the NOCS layouts are tried,
    then the RGB-D folder layouts (which then report the missing intrinsics file).

    Raises:
        DataError: the path is missing or nothing fits, in one line naming what was expected.
    """
    root = Path(path)
    if not root.exists():
        raise DataError(root, "not found")
    if not root.is_dir():
        raise DataError(root, "is not a folder (open a NOCS dataset folder or an RGB-D folder)")
    has_intrinsics = looks_like_rgbd_folder(root) and any(
        (root / name).is_file() for name in ("intrinsics.json", "intrinsics.txt")) and not any(
        root.glob("[0-9]*_meta.txt"))  # a labelled REAL folder with its own camera (an annotation export)
    if not has_intrinsics:
        try:
            return NocsDatasetSource(root, gts_dir=gts_dir)
        except DataError as nocs_error:
            if not looks_like_rgbd_folder(root):
                if not nocs_error.problem.startswith("no NOCS frames"):
                    raise
                raise DataError(root, "no frames found: expected the NOCS layout (NNNN_color.png with "
                                "NNNN_depth.png, e.g. real/test/scene_1) or an RGB-D folder (color/ + "
                                "depth/ + intrinsics.json)") from None
    if gts_dir is not None:
        raise DataError(gts_dir, "--gts applies to NOCS datasets only, not to an RGB-D folder")
    return RgbdFolderSource(root)
