"""RGB-D frames, their ground-truth labels, and sequences of frames."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from .geometry import Intrinsics, ObjectPose


@dataclass(frozen=True)
class InstanceLabel:
    """Ground truth of one object instance in a frame.

    Attributes:
        instance_id: the id in the instance mask (1-based; the meta line's id).
        class_id: NOCS class id (0 = distractor, ignored by training and evaluation).
        mask: (H, W) bool instance mask.
        nocs: (H, W, 3) float32 NOCS map in [0, 1], meaningful inside ``mask``; None if not labelled.
        pose: pose and size when known (from a GT pickle or fitted), else None.
        model_id: the meta line's model name (REAL) or ``synset/model`` (CAMERA).
    """

    instance_id: int
    class_id: int
    mask: np.ndarray
    nocs: np.ndarray | None = None
    pose: ObjectPose | None = None
    model_id: str = ""


@dataclass(frozen=True)
class FrameLabels:
    """All labelled instances of a frame, in instance id order."""

    instances: tuple[InstanceLabel, ...]

    def objects(self) -> tuple[InstanceLabel, ...]:
        """The instances of the six NOCS classes (distractors dropped)."""
        return tuple(inst for inst in self.instances if inst.class_id > 0)


@dataclass(frozen=True)
class Frame:
    """One RGB-D image.

    Attributes:
        rgb: (H, W, 3) uint8, RGB order.
        depth_m: (H, W) float32 metres, 0 where there is no measurement.
        intrinsics: the camera.
        frame_id: a name that identifies the frame in its dataset (e.g. ``scene_1/0000``).
        gt: ground-truth labels, if the data has them.
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    intrinsics: Intrinsics
    frame_id: str
    gt: FrameLabels | None = None


class Sequence:
    """An ordered, lazily loaded list of frames, optionally with camera poses.

    Args:
        frame_ids: the frames' names, in order.
        load_frame: loads frame ``i`` (0-based); called on every access (cache outside if needed).
        camera_to_world: optional (N, 4, 4) camera-to-world pose per frame.
    """

    def __init__(
        self,
        frame_ids: list[str],
        load_frame: Callable[[int], Frame],
        *,
        camera_to_world: np.ndarray | None = None,
    ):
        if camera_to_world is not None:
            camera_to_world = np.asarray(camera_to_world, dtype=np.float64)
            if camera_to_world.shape != (len(frame_ids), 4, 4):
                raise ValueError(
                    f"camera_to_world has shape {camera_to_world.shape}, expected ({len(frame_ids)}, 4, 4)"
                )
        self.frame_ids = list(frame_ids)
        self.camera_to_world = camera_to_world
        self._load_frame = load_frame

    def __len__(self) -> int:
        return len(self.frame_ids)

    def __getitem__(self, index: int) -> Frame:
        if not -len(self) <= index < len(self):
            raise IndexError(f"frame {index} out of range (sequence has {len(self)} frames)")
        return self._load_frame(index % len(self))

    def __iter__(self) -> Iterator[Frame]:
        return (self[i] for i in range(len(self)))
