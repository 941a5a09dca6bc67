"""What an annotation project labels: a sequence of RGB-D frames, or one frame of it as its own static scene.

``open_frames(path)`` opens

- a REAL275-style frame folder (``real/test/scene_1``: ``NNNN_color.png`` + ``NNNN_depth.png``,
  optional ``poses.txt``), or
- a generic RGB-D folder (``color/<name>.png`` + ``depth/<name>.png`` in uint16 mm +
  ``intrinsics.json``, optional ``poses.txt``; ``nocs_studio.io.rgbd_folder``),

as a ``Sequence``; without camera poses the session tracks the camera. With ``frame=NAME`` only
that frame is opened, as a one-frame sequence whose camera is the world (its "reconstruction" is
its own depth points, nothing is tracked): a folder of unrelated captures (a table rearranged
between shots) is labelled frame by frame, each frame into its own project
(``default_project_dir``). CAMERA data (unrelated synthetic composites, already labelled) and
folders of several scenes are refused in one line.

A frame whose depth file is missing or unreadable is loaded with no depth (all zero) and listed in
``depth_problems``, so one bad file does not stop a session.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nocs_studio.errors import DataError
from nocs_studio.frames import Frame, Sequence

SINGLE_FRAME_SOURCE = "frame"
"""``Reconstruction.pose_source`` of a one-frame project: the frame's camera is the world."""


@dataclass(frozen=True)
class OpenedFrames:
    """The frames a project labels.

    Attributes:
        sequence: the frames (one for a single-frame project, whose ``camera_to_world`` is the identity).
        depth_problems: frame index -> why its depth could not be read (filled in as frames load).
        kind: ``"REAL275 folder"`` or ``"RGB-D folder"``.
        single_frame: the chosen frame's name, or None for the whole sequence.
    """

    sequence: Sequence
    depth_problems: dict[int, str]
    kind: str
    single_frame: str | None = None


def _frame_dir_name(frame: str) -> str:
    return "frame_" + "".join(c if c.isalnum() or c in "-_." else "_" for c in frame)


def default_project_dir(path: str | os.PathLike, *, frame: str | None = None) -> Path:
    """``<folder>_annotation`` beside the data (never inside it); one frame's: ``<folder>_annotation/frame_<NAME>``."""
    path = Path(path).resolve()
    root = path.parent / f"{path.name}_annotation"
    return root if frame is None else root / _frame_dir_name(frame)


def _nocs_frames(path: Path, gts_dir) -> tuple[Sequence, dict[int, str], str]:
    from nocs_studio.io.dataset import open_nocs_dataset, open_nocs_sequence
    from nocs_studio.io.nocs_files import read_color

    dataset = open_nocs_dataset(path, gts_dir=gts_dir)
    if not all(r.real for r in dataset.records):
        raise DataError(path, "is CAMERA data (unrelated synthetic frames with their labels), not a sequence to "
                        "annotate: open a REAL275 scene folder or an RGB-D folder (color/ + depth/ + intrinsics.json)")
    sequence = open_nocs_sequence(path, gts_dir=gts_dir)  # one folder: its indices are the dataset's
    problems: dict[int, str] = {}

    def load(index: int) -> Frame:
        depth_file = dataset.scene_depth_file(index)
        try:
            return dataset.load_frame(index)
        except DataError as error:
            if Path(error.path) != depth_file:
                raise
            problems[index] = str(error)
        rgb = read_color(dataset.files(index).color)
        height, width = rgb.shape[:2]
        # the labels' masks stay readable without depth, but a frame without depth is shown and
        # exported from the labels made here, so its GT (a viewing aid only) is left out
        return Frame(rgb=rgb, depth_m=np.zeros((height, width), np.float32),
                     intrinsics=dataset.intrinsics_for_image(index, width, height),
                     frame_id=dataset.frame_ids[index], gt=None)

    return Sequence(list(sequence.frame_ids), load, camera_to_world=sequence.camera_to_world), problems, \
        "REAL275 folder"


def _rgbd_frames(source) -> tuple[Sequence, dict[int, str]]:
    from nocs_studio.io.nocs_files import read_color
    from nocs_studio.io.rgbd_folder import INTRINSICS_NAMES, read_intrinsics_file

    intrinsics_file = next(source.root / n for n in INTRINSICS_NAMES if (source.root / n).is_file())
    problems: dict[int, str] = {}

    def load(index: int) -> Frame:
        try:
            return source.load(index)
        except DataError as error:
            if Path(error.path) == source.color_path(index):
                raise
            problems[index] = str(error)  # the depth file: missing, unreadable, or of another size
        rgb = read_color(source.color_path(index))
        height, width = rgb.shape[:2]
        return Frame(rgb=rgb, depth_m=np.zeros((height, width), np.float32),
                     intrinsics=read_intrinsics_file(intrinsics_file, width, height),
                     frame_id=source.frame_ids[index])

    return Sequence(list(source.frame_ids), load, camera_to_world=source.camera_to_world), problems


def find_frame(root: str | os.PathLike, frame_ids: list[str], name: str) -> int:
    """The index of the frame named ``name``: its id, the id's last part (``0003`` of ``scene_1/0003``), or an index.

    Raises:
        DataError: no such frame (the message lists a few names).
    """
    for candidates in (frame_ids, [f.rpartition("/")[2] for f in frame_ids]):
        if name in candidates:
            return candidates.index(name)
    if name.isdigit() and int(name) < len(frame_ids):
        return int(name)
    shown = ", ".join(f.rpartition("/")[2] for f in frame_ids[:6]) + (", ..." if len(frame_ids) > 6 else "")
    raise DataError(root, f"no frame {name!r} (frames: {shown}; or an index 0..{len(frame_ids) - 1})")


def open_frames(path: str | os.PathLike, *, frame: str | None = None, gts_dir=None) -> OpenedFrames:
    """Open ``path`` as a sequence to annotate, or only its frame ``frame`` (see the module docstring).

    Raises:
        DataError: nothing to annotate there (one line naming the folder and what was expected), CAMERA
            data, several scene folders, or no frame called ``frame``.
    """
    from nocs_studio.io.rgbd_folder import RgbdFolderSource
    from nocs_studio.io.sources import open_source

    root = Path(path)
    source = open_source(root, gts_dir=gts_dir)  # the one dispatcher: REAL275 / CAMERA layout or RGB-D folder
    if isinstance(source, RgbdFolderSource):
        sequence, problems = _rgbd_frames(source)
        kind = "RGB-D folder"
    else:
        sequence, problems, kind = _nocs_frames(root, gts_dir)
    if frame is None:
        return OpenedFrames(sequence, problems, kind)
    index = find_frame(root, sequence.frame_ids, frame)
    one: dict[int, str] = {}

    def load(_: int) -> Frame:
        loaded = sequence[index]
        if index in problems:
            one[0] = problems[index]
        return loaded

    name = sequence.frame_ids[index]
    single = Sequence([name], load, camera_to_world=np.eye(4)[None])
    return OpenedFrames(single, one, kind, name.rpartition("/")[2])
