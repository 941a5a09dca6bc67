"""Object initialisation from the model: the predictor's detections on a keyframe, lifted to the world.

API (used by ``AnnotationSession.add_objects_from_model`` and the viewer's annotation mode):

- ``propose_objects(predictor, sequence, reconstruction, frame_index, *, min_score=0.5,
  existing=None, ...) -> list[ObjectProposal]``: run ``predictor.predict`` on one frame and turn
  every confident detection with a fitted pose into a label box in the world frame;
- ``ObjectProposal``: class, score, the snapped ``world_pose`` / ``size_m`` the label gets, the
  unsnapped ``lifted_pose`` (the detection's pose through the frame's camera pose), the detection.

A detection's NOCS pose (R, t, s, extents) is a box: NOCS is centred at the object's tight box, so
``t`` is the box centre, ``R`` its axes (canonical: y up) and ``s * extents`` its metric size.
Lifted by the frame's camera-to-world pose, it becomes the label's rigid object-to-world pose.

Snapping (the predictor's rotation is its least reliable part, and every NOCS class stands on
the table in the canonical convention): when the support plane is known and the box's y axis is
within ``upright_max_deg`` of the plane normal, the box is turned upright and moved to stand on the
plane (``refine.stand_upright``, keeping its yaw); for a class symmetric about y (bottle, bowl, can)
the yaw means nothing and is snapped to the plane frame's yaw 0 with equal x / z extents, as a
click box is (``init_objects.fit_upright_box``). A box tilted further than ``upright_max_deg`` is
kept as predicted (an object on its side).

Duplicates: a proposal whose box overlaps an object already labelled (3D IoU above
``duplicate_iou``, or centres closer than ``duplicate_distance_m``) is dropped, whatever the
classes (two objects cannot fill the same space), rejected objects included (the user already
ruled on that box); among the proposals themselves the higher score wins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nocs_studio.categories import is_symmetric
from nocs_studio.detection import Detection
from nocs_studio.frames import Sequence
from nocs_studio.geometry import make_transform, oriented_box_iou

from .labels import Labels
from .reconstruct import Reconstruction
from .refine import stand_upright
from .support_plane import SupportPlane


@dataclass(frozen=True)
class ObjectProposal:
    """An object the model found on a keyframe, as a label box in the world frame.

    Attributes:
        class_id: NOCS class id.
        score: the detection's score.
        world_pose: 4x4 rigid object-to-world pose the label gets (snapped, see the module docstring).
        size_m: (3,) metric box extents the label gets.
        lifted_pose: 4x4 the detection's pose through the frame's camera pose, before snapping.
        lifted_size_m: (3,) ``scale * extents`` of the detection, before snapping.
        snapped: whether the box was turned upright onto the support plane.
        frame_index: the keyframe.
        detection: the predictor's detection (mask, NOCS map, fit report).
    """

    class_id: int
    score: float
    world_pose: np.ndarray
    size_m: np.ndarray
    lifted_pose: np.ndarray
    lifted_size_m: np.ndarray
    snapped: bool
    frame_index: int
    detection: Detection


def lift_detection(detection: Detection, camera_to_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(object-to-world 4x4, metric size (3,))`` of a detection's fitted pose seen from ``camera_to_world``."""
    pose = detection.pose
    object_to_camera = make_transform(pose.rotation, pose.translation)
    return np.asarray(camera_to_world, dtype=np.float64) @ object_to_camera, np.asarray(pose.size_m, dtype=np.float64)


def snap_to_plane(world_pose: np.ndarray, size_m: np.ndarray, class_id: int, plane: SupportPlane | None, *,
                  upright_max_deg: float = 30.0) -> tuple[np.ndarray, np.ndarray, bool]:
    """The box turned upright on the plane (yaw 0 and round for symmetric classes); ``(pose, size, snapped)``."""
    size = np.asarray(size_m, dtype=np.float64).copy()
    if plane is None:
        return world_pose, size, False
    cosine = float(np.clip(world_pose[:3, 1] @ plane.normal, -1.0, 1.0))
    if np.degrees(np.arccos(cosine)) > upright_max_deg:
        return world_pose, size, False
    if is_symmetric(class_id):
        size[0] = size[2] = (size[0] + size[2]) / 2
        centre = world_pose[:3, 3]
        frame = plane.frame(centre)  # yaw 0 in the plane's frame, as a click box of a round class
        world_pose = make_transform(frame[:3, :3], centre)
    return stand_upright(world_pose, size, plane), size, True


def _is_duplicate(pose: np.ndarray, size: np.ndarray, boxes: list[tuple[np.ndarray, np.ndarray]], *,
                  iou: float, distance_m: float) -> bool:
    for other_pose, other_size in boxes:
        if np.linalg.norm(pose[:3, 3] - other_pose[:3, 3]) < distance_m:
            return True
        if float(oriented_box_iou(pose, size, other_pose, other_size)) > iou:
            return True
    return False


def propose_objects(
    predictor,
    sequence: Sequence,
    reconstruction: Reconstruction,
    frame_index: int,
    *,
    min_score: float = 0.5,
    existing: Labels | None = None,
    upright_max_deg: float = 30.0,
    duplicate_iou: float = 0.25,
    duplicate_distance_m: float = 0.03,
) -> list[ObjectProposal]:
    """The objects the predictor finds on one frame, as world boxes (see the module docstring).

    Args:
        predictor: anything with ``predict(rgb, depth_m, intrinsics) -> list[Detection]``
            (``nocs_studio.pipeline.Predictor``).
        sequence: the frames.
        reconstruction: camera poses and support plane.
        frame_index: the keyframe.
        min_score: detections scoring lower are ignored.
        existing: the labels whose objects proposals must not duplicate.
        upright_max_deg: boxes tilted less than this from the plane normal are stood upright on it.
        duplicate_iou / duplicate_distance_m: a box overlapping another by more than this 3D IoU,
            or with its centre this close, is a duplicate.

    Returns:
        Proposals in descending score order, duplicates dropped.
    """
    if not 0 <= frame_index < len(sequence):
        raise IndexError(f"frame {frame_index} out of range (sequence has {len(sequence)} frames)")
    frame = sequence[frame_index]
    camera_to_world = reconstruction.camera_to_world[frame_index]
    detections = predictor.predict(frame.rgb, frame.depth_m, frame.intrinsics)
    boxes = [] if existing is None else [(o.world_pose, np.asarray(o.size_m)) for o in existing.objects.values()]
    proposals = []
    for detection in sorted(detections, key=lambda d: -d.score):
        if detection.score < min_score or detection.pose is None or detection.class_id <= 0:
            continue
        lifted, lifted_size = lift_detection(detection, camera_to_world)
        pose, size, snapped = snap_to_plane(lifted, lifted_size, detection.class_id, reconstruction.plane,
                                            upright_max_deg=upright_max_deg)
        if _is_duplicate(pose, size, boxes, iou=duplicate_iou, distance_m=duplicate_distance_m):
            continue
        boxes.append((pose, size))
        proposals.append(ObjectProposal(int(detection.class_id), float(detection.score), pose, size, lifted,
                                        lifted_size, snapped, int(frame_index), detection))
    return proposals
