"""Geometry: camera model, transforms, boxes and their IoU, similarity fitting."""

from __future__ import annotations

from .boxes import BOX_EDGES, box_corners, posed_box_corners
from .camera import (
    CAMERA_INTRINSICS,
    REAL275_INTRINSICS,
    Intrinsics,
    backproject,
    backproject_image,
    project,
)
from .pose import ObjectPose
from .transforms import (
    make_transform,
    random_rotation,
    rotation_about_y,
    rotation_angle_deg,
    rotation_from_axis_angle,
    transform_points,
)

__all__ = [
    "BOX_EDGES",
    "CAMERA_INTRINSICS",
    "REAL275_INTRINSICS",
    "Intrinsics",
    "ObjectPose",
    "backproject",
    "backproject_image",
    "box_corners",
    "make_transform",
    "posed_box_corners",
    "project",
    "random_rotation",
    "rotation_about_y",
    "rotation_angle_deg",
    "rotation_from_axis_angle",
    "transform_points",
]
