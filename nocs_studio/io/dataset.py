"""Reading the public NOCS data (CAMERA and REAL275) as ``Frame`` objects.

``open_nocs_dataset`` accepts any level of the public layout:

- the dataset root holding ``camera/{train,val}/NNNNN/`` and ``real/{train,test}/scene_N/``;
- a split (``camera/val``, ``real/test``) or a folder of splits (``camera``);
- a single frame folder (``camera/val/00000``, ``real/test/scene_1``).

CAMERA frames use the CAMERA camera and, when ``NNNN_composed.png`` exists, the composed depth
(real background + objects) as the frame's depth; the object-only ``_depth.png`` stays available
through ``NocsDataset.object_depth``. REAL frames use the REAL275 camera. Images that are a 4:3
rescaling of 640x480 get the preset rescaled (``Intrinsics.scaled``). A frame folder with a
``poses.txt`` (``camera_poses``) gives its ``Sequence`` the camera-to-world poses.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..frames import Frame, FrameLabels, InstanceLabel, Sequence
from ..geometry import CAMERA_INTRINSICS, REAL275_INTRINSICS, Intrinsics, ObjectPose
from .camera_poses import POSES_FILE, read_camera_poses
from .gt_pickles import FrameGroundTruth, find_gt_pickle, gt_split_name, read_gt_pickle
from .meta import MetaLine, read_meta
from .nocs_files import read_color, read_composed_depth, read_coord, read_depth, read_mask

_COLOR_FILE = re.compile(r"^(\d+)_color\.png$")
_CAMERA_FOLDER = re.compile(r"^\d{5}$")
_REAL_FOLDER = re.compile(r"^scene_\d+$")
FOLDER_INTRINSICS = "intrinsics.json"
"""A REAL frame folder's own camera, when it is not REAL275's (``NocsDataset.intrinsics_for_image``)."""
_EXPECTED_LAYOUT = (
    "expected camera/{train,val}/NNNNN/NNNN_color.png, real/{train,test}/scene_N/NNNN_color.png, "
    "or a folder of NNNN_color.png files"
)


@dataclass(frozen=True)
class FrameFiles:
    """The files of one frame: ``<folder>/<prefix>_<kind>``."""

    folder: Path
    prefix: str

    def _file(self, suffix: str) -> Path:
        return self.folder / f"{self.prefix}_{suffix}"

    @property
    def color(self) -> Path:
        return self._file("color.png")

    @property
    def depth(self) -> Path:
        """Depth PNG (object-only synthetic depth in CAMERA)."""
        return self._file("depth.png")

    @property
    def composed(self) -> Path:
        """CAMERA composed depth (real background + objects)."""
        return self._file("composed.png")

    @property
    def mask(self) -> Path:
        return self._file("mask.png")

    @property
    def coord(self) -> Path:
        return self._file("coord.png")

    @property
    def meta(self) -> Path:
        return self._file("meta.txt")


@dataclass(frozen=True)
class FrameRecord:
    """Where a frame lives and what kind of data it is.

    Attributes:
        frame_id: the frame's name in its dataset, e.g. ``scene_1/0000`` or ``camera/val/00000/0003``.
        files: its files.
        real: True for REAL data, False for CAMERA.
        split: the split folder name (``train``, ``val``, ``test``), i.e. the frame folder's parent.
    """

    frame_id: str
    files: FrameFiles
    real: bool
    split: str

    @property
    def folder_name(self) -> str:
        return self.files.folder.name

    @property
    def gt_split(self) -> str:
        """The public GT split name: ``val``, ``train``, ``real_test``, ``real_train``."""
        return gt_split_name(real=self.real, split=self.split)


def _natural_key(name: str) -> tuple:
    """Sort ``scene_2`` before ``scene_10``."""
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name))


def _frame_prefixes(folder: Path) -> list[str]:
    try:
        names = [entry.name for entry in os.scandir(folder) if entry.is_file()]
    except OSError:
        return []
    prefixes = [m.group(1) for m in map(_COLOR_FILE.match, names) if m]
    return sorted(prefixes, key=int)


def _subfolders(folder: Path) -> list[Path]:
    try:
        entries = [Path(e.path) for e in os.scandir(folder) if e.is_dir() and not e.name.startswith(".")]
    except OSError:
        return []
    return sorted(entries, key=lambda p: _natural_key(p.name))


def _is_real(folder: Path, first_prefix: str, *, assume_real: bool | None) -> bool:
    """CAMERA or REAL: the folder's name, an ancestor named camera/real, the meta columns, composed depth."""
    if _REAL_FOLDER.match(folder.name):
        return True
    if _CAMERA_FOLDER.match(folder.name):
        return False
    for ancestor in folder.resolve().parents[:2]:  # <source>/<split>/<folder>
        if ancestor.name in ("real", "camera"):
            return ancestor.name == "real"
    files = FrameFiles(folder, first_prefix)
    if files.meta.is_file():
        lines = read_meta(files.meta)
        if lines:
            return lines[0].synset_id is None
    if files.composed.is_file():
        return False
    if assume_real is not None:
        return assume_real
    raise DataError(
        folder,
        "cannot tell whether these frames are CAMERA or REAL data (name the folder NNNNN or scene_N, "
        "or pass intrinsics)",
    )


def _find_frame_folders(path: Path) -> list[Path]:
    """Frame folders at the shallowest level: the path, its children, grandchildren, or camera/real splits."""
    if _frame_prefixes(path):
        return [path]
    level = [path]
    for _depth in range(2):
        level = [child for folder in level for child in _subfolders(folder)]
        found = [folder for folder in level if _frame_prefixes(folder)]
        if found:
            return found
    found = []
    for source in ("camera", "real"):  # the dataset root: <root>/<source>/<split>/<folder>
        for split in _subfolders(path / source):
            found.extend(folder for folder in _subfolders(split) if _frame_prefixes(folder))
    return found


class NocsDataset:
    """Frames of the public NOCS data, loaded lazily by index.

    Use ``open_nocs_dataset`` to build one.

    Attributes:
        root: the path that was opened.
        records: per frame, where it lives (``FrameRecord``).
        frame_ids: the frames' names, in order (folders in natural order, frames by number).
        intrinsics: the 640x480 camera of the data (CAMERA or REAL275 preset, or the one passed
            in); None when the path mixes CAMERA and REAL frames.
        gts_dir: the folder of GT pickles whose poses are attached to the labels, if any.
    """

    def __init__(
        self,
        root: Path,
        records: list[FrameRecord],
        *,
        intrinsics: Intrinsics | None,
        gts_dir: Path | None,
        intrinsics_override: bool,
    ):
        self.root = root
        self.records = records
        self.frame_ids = [r.frame_id for r in records]
        self.intrinsics = intrinsics
        self.gts_dir = gts_dir
        self._intrinsics_override = intrinsics_override

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, index: int) -> Frame:
        return self.load_frame(index)

    def __iter__(self) -> Iterator[Frame]:
        return (self.load_frame(i) for i in range(len(self)))

    def _record(self, index: int) -> FrameRecord:
        if not -len(self) <= index < len(self):
            raise IndexError(f"frame {index} out of range (dataset has {len(self)} frames)")
        return self.records[index]

    def files(self, index: int) -> FrameFiles:
        """The files of frame ``index``."""
        return self._record(index).files

    def camera_preset(self, index: int) -> Intrinsics:
        """The 640x480 camera of frame ``index`` (the passed-in intrinsics, else the preset)."""
        record = self._record(index)
        if self._intrinsics_override:
            return self.intrinsics
        return REAL275_INTRINSICS if record.real else CAMERA_INTRINSICS

    def intrinsics_for_image(self, index: int, width: int, height: int) -> Intrinsics:
        """The camera of frame ``index`` for an image of ``width`` x ``height`` pixels.

        A REAL frame folder with an ``intrinsics.json`` (``rgbd_folder.read_intrinsics_file``'s
        format; annotation exports of other cameras write one) uses it instead of the preset.

        Raises:
            DataError: the size is neither the preset's nor a same-aspect rescaling of it.
        """
        own = self.files(index).folder / FOLDER_INTRINSICS
        if not self._intrinsics_override and self._record(index).real and own.is_file():
            from .rgbd_folder import read_intrinsics_file

            return read_intrinsics_file(own, width, height)  # a REAL folder of another camera (an annotation export)
        preset = self.camera_preset(index)
        if (width, height) == (preset.width, preset.height):
            return preset
        factor = width / preset.width
        if abs(height - preset.height * factor) < 0.5:
            return preset.scaled(factor)
        raise DataError(
            self.files(index).color,
            f"image is {width}x{height}, but the camera is {preset.width}x{preset.height} "
            "(or a same-aspect rescaling of it)",
        )

    def object_depth(self, index: int) -> np.ndarray:
        """Depth of ``_depth.png`` (object-only in CAMERA), float32 metres."""
        return read_depth(self.files(index).depth)

    def scene_depth_file(self, index: int) -> Path:
        """The file of the frame's depth: CAMERA ``_composed.png`` when it exists, else ``_depth.png``."""
        record = self._record(index)
        if not record.real and record.files.composed.is_file():
            return record.files.composed
        return record.files.depth

    def scene_depth(self, index: int) -> np.ndarray:
        """The frame's depth (float32 metres) from ``scene_depth_file``."""
        path = self.scene_depth_file(index)
        return read_composed_depth(path) if path == self.files(index).composed else read_depth(path)

    def meta(self, index: int) -> list[MetaLine] | None:
        """The frame's meta lines, or None when it has no ``_meta.txt``."""
        files = self.files(index)
        return read_meta(files.meta) if files.meta.is_file() else None

    def ground_truth(self, index: int) -> FrameGroundTruth | None:
        """The frame's GT pickle under ``gts_dir``, or None (no ``gts_dir`` or no file)."""
        if self.gts_dir is None:
            return None
        record = self._record(index)
        path = find_gt_pickle(self.gts_dir, record.gt_split, record.folder_name, record.files.prefix)
        return read_gt_pickle(path) if path is not None else None

    def load_frame(self, index: int) -> Frame:
        """Read frame ``index``: colour, depth and, where a meta file exists, its labels.

        Raises:
            DataError: naming the file, for a missing, corrupt or mis-sized file.
        """
        record = self._record(index)
        rgb = read_color(record.files.color)
        height, width = rgb.shape[:2]
        depth = self.scene_depth(index)
        _check_size(self.scene_depth_file(index), depth, (height, width))
        return Frame(
            rgb=rgb,
            depth_m=depth,
            intrinsics=self.intrinsics_for_image(index, width, height),
            frame_id=record.frame_id,
            gt=self._labels(index, (height, width)),
        )

    def _labels(self, index: int, shape: tuple[int, int]) -> FrameLabels | None:
        files = self.files(index)
        lines = self.meta(index)
        if lines is None:
            return None
        ids = read_mask(files.mask)
        _check_size(files.mask, ids, shape)
        nocs = None
        if files.coord.is_file():
            nocs = read_coord(files.coord)
            _check_size(files.coord, nocs, shape)
            nocs.setflags(write=False)  # shared by the frame's instances
        poses = _match_poses(lines, ids, self.ground_truth(index))
        instances = tuple(
            InstanceLabel(
                instance_id=line.instance_id,
                class_id=line.class_id,
                mask=ids == line.instance_id,
                nocs=nocs,
                pose=poses.get(line.instance_id),
                model_id=line.model_key,
            )
            for line in lines
        )
        return FrameLabels(instances)

    def folders(self) -> list[str]:
        """The frame folders' names relative to the dataset (``scene_1``, ``camera/val/00000``...)."""
        seen: dict[str, None] = {}
        for record in self.records:
            seen.setdefault(record.frame_id.rpartition("/")[0], None)
        return list(seen)

    def sequence(self, folder: str | None = None) -> Sequence:
        """The frames of one folder (a REAL scene, a CAMERA folder) as a lazily loaded ``Sequence``.

        Args:
            folder: one of ``folders()``; may be omitted when the dataset has a single folder.
        """
        folders = self.folders()
        if folder is None:
            if len(folders) != 1:
                raise ValueError(f"the dataset has {len(folders)} folders: name one of them")
            folder = folders[0]
        indices = [i for i, r in enumerate(self.records) if r.frame_id.rpartition("/")[0] == folder]
        if not indices:
            raise ValueError(f"no folder {folder!r} in the dataset (have {', '.join(folders[:5])}...)")
        return Sequence(
            [self.frame_ids[i] for i in indices],
            lambda i: self.load_frame(indices[i]),
            camera_to_world=self._camera_poses(indices),
        )

    def _camera_poses(self, indices: list[int]) -> np.ndarray | None:
        """The frames' camera-to-world poses from their folder's ``poses.txt`` (line k: frame k), or None."""
        path = self.records[indices[0]].files.folder / POSES_FILE
        if not path.is_file():
            return None
        poses = read_camera_poses(path)
        numbers = [int(self.records[i].files.prefix) for i in indices]
        if max(numbers) >= len(poses):
            raise DataError(path, f"holds {len(poses)} poses, but the folder has frame {max(numbers):04d}")
        return poses[numbers]


def _check_size(path: Path, array: np.ndarray, shape: tuple[int, int]) -> None:
    if array.shape[:2] != shape:
        raise DataError(
            path, f"image is {array.shape[1]}x{array.shape[0]}, but the colour image is {shape[1]}x{shape[0]}"
        )


def _match_poses(
    lines: list[MetaLine], ids: np.ndarray, gt: FrameGroundTruth | None
) -> dict[int, ObjectPose]:
    """Instance id -> GT pose, when the GT pickle's objects can be matched to the meta lines.

    Files that list their instance ids are matched by id. Public GT files list the non-distractor
    instances in id order (some leave out instances that are not visible), so they are matched by
    position when the class ids agree; otherwise no poses are attached.
    """
    if gt is None or len(gt) == 0:
        return {}
    if gt.instance_ids is not None:
        order = [int(i) for i in gt.instance_ids]
    else:
        objects = [line for line in lines if line.class_id > 0]
        visible = set(np.unique(ids).tolist())
        candidates = (objects, [line for line in objects if line.instance_id in visible])
        gt_classes = [int(c) for c in gt.class_ids]
        order = next(([line.instance_id for line in c] for c in candidates
                      if [line.class_id for line in c] == gt_classes), None)
        if order is None:
            return {}
    poses = {}
    for index, instance_id in enumerate(order):
        pose = gt.pose(index)
        if pose is not None:
            poses[instance_id] = pose
    return poses


def find_gts_dir(data: str | os.PathLike) -> Path | None:
    """The ``gts`` folder next to the ``camera`` / ``real`` folders that ``data`` lies in, if any.

    ``data`` may be the dataset root or a split / frame folder below it (up to three levels); a
    path that is not a folder has none.
    """
    data = Path(data)
    if not data.is_dir():
        return None
    for folder in (data, *data.resolve().parents[:3]):
        if (folder / "gts").is_dir() and ((folder / "camera").is_dir() or (folder / "real").is_dir()):
            return folder / "gts"
    return None


def open_nocs_dataset(
    path: str | os.PathLike,
    *,
    gts_dir: str | os.PathLike | None = None,
    intrinsics: Intrinsics | None = None,
) -> NocsDataset:
    """Open NOCS data at any level of the public layout (see the module docstring).

    Args:
        path: dataset root, a split, or a frame folder.
        gts_dir: optional ``gts`` folder (or one split of it): its poses are attached to the labels.
        intrinsics: the camera (640x480-based) to use instead of the CAMERA / REAL275 presets.

    Raises:
        DataError: the path does not exist or holds no NOCS frames.
    """
    root = Path(path)
    if not root.exists():
        raise DataError(root, "not found")
    if not root.is_dir():
        raise DataError(root, f"is not a folder ({_EXPECTED_LAYOUT})")
    if gts_dir is not None and not Path(gts_dir).is_dir():
        raise DataError(gts_dir, "GT folder not found")
    folders = _find_frame_folders(root)
    if not folders:
        raise DataError(root, f"no NOCS frames found under {root} ({_EXPECTED_LAYOUT})")
    base = root.parent if folders == [root] else root
    records = []
    for folder in folders:
        prefixes = _frame_prefixes(folder)
        real = _is_real(folder, prefixes[0], assume_real=True if intrinsics is not None else None)
        relative = folder.relative_to(base).as_posix()
        split = folder.resolve().parent.name
        records.extend(
            FrameRecord(f"{relative}/{prefix}", FrameFiles(folder, prefix), real, split) for prefix in prefixes
        )
    override = intrinsics is not None
    if intrinsics is None:
        kinds = {r.real for r in records}
        intrinsics = None if len(kinds) > 1 else (REAL275_INTRINSICS if kinds == {True} else CAMERA_INTRINSICS)
    return NocsDataset(
        root,
        records,
        intrinsics=intrinsics,
        gts_dir=Path(gts_dir) if gts_dir is not None else None,
        intrinsics_override=override,
    )


def open_nocs_sequence(
    path: str | os.PathLike,
    *,
    gts_dir: str | os.PathLike | None = None,
    intrinsics: Intrinsics | None = None,
) -> Sequence:
    """One frame folder (e.g. a REAL scene ``real/test/scene_1``) as a ``Sequence`` of frames.

    Raises:
        DataError: the path holds no frames, or several folders of them.
    """
    dataset = open_nocs_dataset(path, gts_dir=gts_dir, intrinsics=intrinsics)
    folders = dataset.folders()
    if len(folders) != 1:
        raise DataError(path, f"holds {len(folders)} frame folders; open one of them as a sequence")
    return dataset.sequence(folders[0])
