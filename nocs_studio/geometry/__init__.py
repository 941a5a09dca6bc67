"""Geometry: camera model, transforms, boxes and their IoU, similarity fitting."""

from __future__ import annotations

from .boxes import BOX_EDGES, box_corners, posed_box_corners
from .box_iou import oriented_box_intersection_volume, oriented_box_iou
from .camera import (
    CAMERA_INTRINSICS,
    REAL275_INTRINSICS,
    Intrinsics,
    backproject,
    backproject_image,
    project,
)
from .pose import ObjectPose
from .similarity import FitError, SimilarityFit, fit_similarity, umeyama, umeyama_batch
from .similarity_nocs2019 import fit_similarity_nocs2019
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
    "FitError",
    "SimilarityFit",
    "fit_similarity",
    "fit_similarity_nocs2019",
    "umeyama",
    "umeyama_batch",
    "CAMERA_INTRINSICS",
    "REAL275_INTRINSICS",
    "Intrinsics",
    "ObjectPose",
    "backproject",
    "backproject_image",
    "box_corners",
    "make_transform",
    "oriented_box_intersection_volume",
    "oriented_box_iou",
    "posed_box_corners",
    "project",
    "random_rotation",
    "rotation_about_y",
    "rotation_angle_deg",
    "rotation_from_axis_angle",
    "transform_points",
]
