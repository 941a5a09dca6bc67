"""Annotation engine (no UI): label store, reconstruction, object initialisation.

Public names are re-exported here; the implementation lives in small modules:

- ``labels``: the label state (JSON data) and its read-only views;
- ``operations``: edit operations with their inverses, and the undo history;
- ``journal``: the append-only, checksummed edit journal;
- ``store``: ``LabelStore``, a project folder with journaled edits, snapshots and writer locking;
- ``tracking``: frame-to-model RGB-D tracking, TSDF fusion, ATE;
- ``point_map``: the frames' measured points (pose refinement, object fitting);
- ``support_plane``: the table plane and gravity;
- ``reconstruct``: ``reconstruct(sequence)`` tying those together;
- ``trajectory_file``: the project's saved trajectory (the labels' world frame);
- ``init_objects``: a click to an upright box (segmentation above the plane, footprint fit);
- ``sim_scan``: a synthetic tabletop scan with known poses and boxes, for tests and benchmarks;
- ``sim_eval``: the engine's accuracy on such a scan (ATE, clicked boxes).

open3d and OpenCV are imported only inside the functions that use them.
"""

from __future__ import annotations

from .init_objects import BoxInit, InitError, click_to_world, init_box_from_click
from .labels import FRAME_STATUSES, OBJECT_STATUSES, SCHEMA_VERSION, LabelEditError, Labels, ObjectLabel
from .reconstruct import Reconstruction, reconstruct
from .store import LabelStore
from .support_plane import SupportPlane, find_support_plane
from .tracking import TrackingQuality, TrackingSettings, absolute_trajectory_error

__all__ = [
    "FRAME_STATUSES",
    "OBJECT_STATUSES",
    "SCHEMA_VERSION",
    "BoxInit",
    "InitError",
    "LabelEditError",
    "LabelStore",
    "Labels",
    "ObjectLabel",
    "Reconstruction",
    "SupportPlane",
    "TrackingQuality",
    "TrackingSettings",
    "absolute_trajectory_error",
    "click_to_world",
    "find_support_plane",
    "init_box_from_click",
    "reconstruct",
]
