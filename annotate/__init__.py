"""Annotation engine (no UI): label store, reconstruction, object initialisation, refinement, label rendering, export.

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
- ``object_model``: an object's scan (units checked) or its class template, as a ``ShapeInstance``;
- ``refine``: ICP of the model against the fused scene, and the template's size;
- ``render_labels``: per-frame instance masks, NOCS maps, handle visibility (one raycast scene);
- ``propagate``: the labels' world poses into every frame (per-frame overrides included);
- ``export``: the REAL275 layout (and BOP), written whole or not at all;
- ``open_frames``: what a project labels: a REAL275 or RGB-D folder as a sequence, or one frame of it;
- ``click_region``: a single frame's clicked object, split from touching neighbours at depth jumps;
- ``session``: a sequence, its project and reconstruction, and the engine's actions (the CLI's and UI's);
- ``init_from_model``: the predictor's detections on a keyframe as proposed objects in the world;
- ``quality``: per-frame review measures (depth residual, mask vs depth segment, reprojection) and flags;
- ``retrain``: ``RetrainJob``, fine-tuning a checkpoint on exported labels in the background;
- ``sequence_eval``: the engine's accuracy on a generated sequence, end to end;
- ``sim_scan``: a synthetic tabletop scan with known poses and boxes, for tests and benchmarks;
- ``sim_eval``: the engine's accuracy on such a scan (ATE, clicked boxes).

open3d and OpenCV are imported only inside the functions that use them.
"""

from __future__ import annotations

from .export import ExportSummary, export_real275
from .init_from_model import ObjectProposal, propose_objects
from .click_region import RegionSettings, single_frame_object_index
from .init_objects import BoxInit, InitError, click_to_world, init_box_from_click
from .labels import FRAME_STATUSES, OBJECT_STATUSES, SCHEMA_VERSION, LabelEditError, Labels, ObjectLabel
from .object_model import ObjectModel, category_template, load_scan
from .open_frames import OpenedFrames, default_project_dir, open_frames
from .propagate import label_objects, propagate
from .quality import QualityThresholds, ReviewReport, measure_frames, review_frames
from .reconstruct import Reconstruction, reconstruct
from .refine import RefineSettings, Refinement, refine_object
from .render_labels import LabelObject, LabelRenderer, RenderedLabels
from .retrain import RetrainJob, RetrainProgress
from .session import AnnotationSession
from .store import LabelStore
from .support_plane import SupportPlane, find_support_plane
from .tracking import TrackingQuality, TrackingSettings, absolute_trajectory_error

__all__ = [
    "AnnotationSession",
    "ExportSummary",
    "LabelObject",
    "LabelRenderer",
    "ObjectModel",
    "RefineSettings",
    "Refinement",
    "RenderedLabels",
    "category_template",
    "export_real275",
    "label_objects",
    "load_scan",
    "propagate",
    "refine_object",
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
    "ObjectProposal",
    "propose_objects",
    "QualityThresholds",
    "ReviewReport",
    "measure_frames",
    "review_frames",
    "RetrainJob",
    "RetrainProgress",
    "OpenedFrames",
    "default_project_dir",
    "open_frames",
    "RegionSettings",
    "single_frame_object_index",
]
