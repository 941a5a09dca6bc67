"""Review: per-frame, per-object quality of the labels against the frames' measured depth, and automatic flags.

API (used by the viewer's review panel):

- ``review_frames(session, *, frames=None, thresholds=QualityThresholds(), write=True, progress=None)
  -> ReviewReport``: render the labels into the frames, measure them, and (``write``) store the
  flags in the project;
- ``QualityThresholds``: the flag thresholds (documented per field);
- ``ReviewReport`` / ``FrameQuality`` / ``ObjectQuality``: the numbers and flags;
- ``REVIEW_FLAGS``: the flags the review owns.

The labels are rendered as the export renders them (``render_labels``: occluded by the measured
depth). Per visible object:

- depth residual (mm): the median of |rendered - measured| depth over its mask pixels where both
  are valid. A correct label sits on its surface (sensor noise: a few mm); a label too near the
  camera, or slid sideways onto its own edges, shows as a residual. (A label pushed behind the
  surface is hidden by the measured depth instead: its pixels count as occluded.)
- mask agreement: the IoU of the rendered mask with a depth-segmented mask. The depth segment is
  independent of the label's exact pose: around the mask (its box grown by a quarter of its size),
  the measured pixels above the support plane (by ``segment_clearance_m``: not the table), within
  ``segment_depth_margin_m`` of the rendered depth range, not rendered as another labelled object,
  in the connected regions that touch the rendered mask. Chosen over "the outline lies on depth
  edges" because an object's outline against the table it stands on is not a depth edge.
- reprojection error (px): the 2D distance between the rendered mask's centroid and the depth
  segment's (how far the label is drawn from where the depth says the object is).

Flags (``REVIEW_FLAGS``), per object and frame (an object's flags in a frame go to its frame entry,
the frame's own and the union of its objects' go to the frame state):

- ``missing_depth``: the frame has less than ``min_valid_depth`` of its pixels with depth (its depth
  file is missing, say), or an object has less than ``min_object_depth`` of its mask with depth;
- ``untracked``: the frame's camera pose was predicted, not tracked (its labels may be off);
- ``depth_residual``: residual above ``depth_residual_mm``;
- ``mask_edges``: mask IoU below ``min_mask_iou``;
- ``reprojection``: reprojection error above ``reprojection_ratio`` of the mask's size (the square
  root of its area plus the hidden pixels), at least ``min_reprojection_px``;
- ``occluded``: more than ``max_occluded`` of the object's pixels are hidden by the measured
  depth (a hand, another object, or a label pushed behind the surface: a human should look).

An object showing fewer than ``min_pixels`` pixels (at the image edge, far away) is not judged.
Writing never touches a status (``ok`` / ``bad`` are a human's), a pose override, or a flag the
review does not own; the whole review is one journaled edit (one undo step), built under the
store's lock from the labels as they are then, so a status set meanwhile by another writer stays.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from nocs_studio.geometry import transform_points

from .propagate import label_objects
from .render_labels import LabelObject, LabelRenderer, RenderedLabels

REVIEW_FLAGS = ("missing_depth", "untracked", "depth_residual", "mask_edges", "reprojection", "occluded")
"""The flags ``review_frames`` sets and clears (other flags on an entry are left alone)."""


@dataclass(frozen=True)
class QualityThresholds:
    """When the review flags a frame or an object (see the module docstring).

    Attributes:
        min_valid_depth: a frame with a smaller share of pixels with depth is ``missing_depth``
            (the tracker's own cut, ``TrackingSettings.min_valid_depth``).
        min_object_depth: an object with a smaller share of its mask with depth is ``missing_depth``.
        depth_residual_mm: ``depth_residual`` above this median |rendered - measured| (sensor noise
            on the generated sequences with their scans: 0.8-1.1 mm; a label 2 cm off: 8-19 mm;
            a template's shape differs from the object's, which adds to it).
        min_mask_iou: ``mask_edges`` below this IoU with the depth segment (correct labels on the
            generated sequences: 0.79-0.99, small objects lowest; a gross error, an object
            labelled where there is none, falls far below).
        reprojection_ratio: ``reprojection`` above this share of the mask's size (correct labels
            on the generated sequences: at most 1.7 px at 160x120; a label 2 cm off: 2.2-3.4 px).
        min_reprojection_px: ... and above this many pixels (a pixel's rounding is not an error).
        max_occluded: ``occluded`` above this share of the object's pixels hidden.
        min_pixels: objects showing fewer pixels are not judged.
        segment_clearance_m: the depth segment starts this high above the support plane.
        segment_depth_margin_m: the depth segment spans the rendered depths +- this.
        segment_agree_m: a pixel near the table joins the depth segment only where the label's
            own rendered depth agrees with it to this.
        segment_edge_m: neighbouring pixels whose measured depths differ by more than this are
            on a depth edge, which separates the depth segment from what it touches.
    """

    min_valid_depth: float = 0.05
    min_object_depth: float = 0.2
    depth_residual_mm: float = 5.0
    min_mask_iou: float = 0.75
    reprojection_ratio: float = 0.05
    min_reprojection_px: float = 2.0
    max_occluded: float = 0.5
    min_pixels: int = 30
    segment_clearance_m: float = 0.006
    segment_depth_margin_m: float = 0.03
    segment_edge_m: float = 0.015
    segment_agree_m: float = 0.005


@dataclass(frozen=True)
class ObjectQuality:
    """One object's label in one frame, measured against the frame's depth.

    Attributes:
        object_id: the store's id.
        pixels: visible (rendered, not occluded) pixels.
        occluded_fraction: share of its rendered pixels hidden by the measured depth.
        depth_coverage: share of the visible pixels with measured depth.
        depth_residual_mm: median |rendered - measured| depth, mm (NaN when not judged).
        mask_iou: IoU of the mask with the depth segment (NaN when not judged).
        reprojection_px: centroid distance mask / depth segment, pixels (NaN when not judged).
        flags: the review's flags for it in this frame.
    """

    object_id: str
    pixels: int
    occluded_fraction: float
    depth_coverage: float
    depth_residual_mm: float
    mask_iou: float
    reprojection_px: float
    flags: tuple[str, ...]


@dataclass(frozen=True)
class FrameQuality:
    """One frame's review.

    Attributes:
        index / frame_id: the frame.
        valid_depth: share of its pixels with measured depth.
        tracked: whether its camera pose was tracked (or given by the sequence).
        objects: the objects showing in it (at least one pixel, or hidden ones).
        flags: its own flags plus the union of its objects' flags.
    """

    index: int
    frame_id: str
    valid_depth: float
    tracked: bool
    objects: tuple[ObjectQuality, ...]
    flags: tuple[str, ...]


@dataclass(frozen=True)
class ReviewReport:
    """The review of some frames.

    Attributes:
        frames: per frame reviewed, in order.
        edits: journal edits written (0 or 1: the review is one batch; 0 when nothing changed).
    """

    frames: tuple[FrameQuality, ...]
    edits: int

    @property
    def flagged(self) -> tuple[int, ...]:
        """Indices of the frames with any flag."""
        return tuple(f.index for f in self.frames if f.flags)


def _depth_segment(rendered: RenderedLabels, instance_id: int, depth_m: np.ndarray, intrinsics,
                   camera_to_world: np.ndarray, plane, thresholds: QualityThresholds) -> np.ndarray:
    """(H, W) bool: the measured pixels that make up the object around its rendered mask (module docstring)."""
    import cv2

    visible = rendered.instance_ids == instance_id
    rows, cols = np.nonzero(visible)
    h, w = visible.shape
    pad = max(3, int(round(0.25 * max(np.ptp(rows) + 1, np.ptp(cols) + 1))))
    r0, r1 = max(0, rows.min() - pad), min(h, rows.max() + pad + 1)
    c0, c1 = max(0, cols.min() - pad), min(w, cols.max() + pad + 1)
    measured = depth_m[r0:r1, c0:c1]
    drawn = rendered.depth_m[visible]
    margin = thresholds.segment_depth_margin_m
    candidate = (np.isfinite(measured) & (measured > max(0.0, float(drawn.min()) - margin))
                 & (measured < float(drawn.max()) + margin))
    others = rendered.instance_ids[r0:r1, c0:c1]
    candidate &= (others == 0) | (others == instance_id)
    if plane is not None and candidate.any():
        vv, uu = np.nonzero(candidate)
        z = measured[vv, uu].astype(np.float64)
        k = intrinsics
        points = np.stack([(uu + c0 - k.cx) * z / k.fx, (vv + r0 - k.cy) * z / k.fy, z], axis=1)
        above = plane.height(transform_points(camera_to_world, points)) > thresholds.segment_clearance_m
        # near the table, only where the label's own surface is (a mug's inner floor, the foot of
        # a bottle): those pixels cannot tell the object from the table by height
        drawn_here = rendered.depth_m[r0:r1, c0:c1][vv, uu]
        on_label = (others[vv, uu] == instance_id) & (np.abs(z - drawn_here) < thresholds.segment_agree_m)
        drop = ~above & ~on_label
        candidate[vv[drop], uu[drop]] = False
    # depth edges cut the object off whatever touches it in the image at another depth (a thing
    # behind its rim); the edge pixels themselves are given back to the regions they border
    jump = np.zeros_like(candidate)
    for axis in (0, 1):
        step = np.abs(np.diff(measured, axis=axis)) > thresholds.segment_edge_m
        if axis == 0:
            jump[1:] |= step
            jump[:-1] |= step
        else:
            jump[:, 1:] |= step
            jump[:, :-1] |= step
    count, components = cv2.connectedComponents((candidate & ~jump).astype(np.uint8), connectivity=4)
    touching = np.unique(components[visible[r0:r1, c0:c1] & candidate & ~jump])
    segment = np.zeros_like(visible)
    if count > 1 and touching.size:
        inner = np.isin(components, touching[touching > 0]).astype(np.uint8)
        grown = cv2.dilate(inner, np.ones((3, 3), np.uint8)).astype(bool)
        segment[r0:r1, c0:c1] = inner.astype(bool) | (grown & candidate & jump)
    return segment


def _centroid(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    return np.array([cols.mean(), rows.mean()])


def _object_quality(object_id: str, index: int, rendered: RenderedLabels, instance_id: int, depth_m: np.ndarray,
                    intrinsics, camera_to_world: np.ndarray, plane, frame_has_depth: bool,
                    thresholds: QualityThresholds) -> ObjectQuality:
    pixels, hidden = rendered.pixel_counts[index], rendered.occluded_counts[index]
    occluded = hidden / (pixels + hidden) if pixels + hidden else 0.0
    nan = float("nan")
    flags = []
    if pixels + hidden >= thresholds.min_pixels and occluded > thresholds.max_occluded:
        flags.append("occluded")
    if pixels < thresholds.min_pixels:
        return ObjectQuality(object_id, pixels, occluded, nan, nan, nan, nan, tuple(flags))
    visible = rendered.instance_ids == instance_id
    measured = depth_m[visible]
    has_depth = np.isfinite(measured) & (measured > 0)
    coverage = float(has_depth.mean())
    if not frame_has_depth or coverage < thresholds.min_object_depth:
        return ObjectQuality(object_id, pixels, occluded, coverage, nan, nan, nan, tuple(flags + ["missing_depth"]))
    residual_mm = 1000.0 * float(np.median(np.abs(measured[has_depth] - rendered.depth_m[visible][has_depth])))
    segment = _depth_segment(rendered, instance_id, depth_m, intrinsics, camera_to_world, plane, thresholds)
    measured_mask = visible & (depth_m > 0)  # the depth segment cannot hold pixels without depth
    if segment.any():
        iou = float(np.count_nonzero(segment & measured_mask) / np.count_nonzero(segment | measured_mask))
        reprojection = float(np.linalg.norm(_centroid(segment) - _centroid(measured_mask)))
    else:
        iou, reprojection = 0.0, float("inf")
    size_px = np.sqrt(pixels + hidden)
    if residual_mm > thresholds.depth_residual_mm:
        flags.append("depth_residual")
    if iou < thresholds.min_mask_iou:
        flags.append("mask_edges")
    if reprojection > max(thresholds.min_reprojection_px, thresholds.reprojection_ratio * size_px):
        flags.append("reprojection")
    return ObjectQuality(object_id, pixels, occluded, coverage, residual_mm, iou, reprojection, tuple(flags))


def measure_frames(session, *, frames: list[int] | None = None, thresholds: QualityThresholds = QualityThresholds(),
                   progress: Callable[[int, int], None] | None = None) -> list[FrameQuality]:
    """The quality of the labels in some frames (all by default); writes nothing.

    Args:
        session: an ``AnnotationSession``.
        frames: frame indices (default: every frame).
        thresholds: see ``QualityThresholds``.
        progress: ``progress(done, total)`` per frame.
    """
    sequence, rec = session.sequence, session.reconstruction
    labels = session.store.labels
    kept = [label for label in labels.objects.values() if label.status != "rejected"]
    indices = list(range(len(sequence))) if frames is None else [int(i) for i in frames]
    if not kept:
        objects: list[LabelObject] = []
    else:
        objects = label_objects(labels, base_dir=session.project_dir)
    shared = LabelRenderer(objects, sequence[0].intrinsics) if objects else None
    out = []
    for done, index in enumerate(indices, start=1):
        frame = sequence[index]
        frame_id = sequence.frame_ids[index]
        depth = np.nan_to_num(np.asarray(frame.depth_m, dtype=np.float32), nan=0.0)
        valid = float(np.mean(depth > 0))
        tracked = bool(rec.quality.tracked[index])
        frame_flags = []
        if valid < thresholds.min_valid_depth:
            frame_flags.append("missing_depth")
        if not tracked:
            frame_flags.append("untracked")
        qualities = []
        if objects:
            posed = [replace(o, world_pose=label.pose_in_frame(frame_id)) for o, label in zip(objects, kept)]
            renderer = shared if all(p.world_pose is o.world_pose for p, o in zip(posed, objects)) else \
                LabelRenderer(posed, frame.intrinsics)
            camera_to_world = rec.camera_to_world[index]
            rendered = renderer.render(camera_to_world, measured_depth_m=depth)
            for k, (obj, label) in enumerate(zip(objects, kept)):
                if rendered.pixel_counts[k] + rendered.occluded_counts[k] == 0:
                    continue
                qualities.append(_object_quality(label.object_id, k, rendered, obj.instance_id, depth,
                                                 frame.intrinsics, camera_to_world, rec.plane,
                                                 valid >= thresholds.min_valid_depth, thresholds))
        flags = sorted(set(frame_flags).union(*(q.flags for q in qualities)))
        out.append(FrameQuality(index, frame_id, valid, tracked, tuple(qualities), tuple(flags)))
        if progress is not None:
            progress(done, len(indices))
    return out


class _Unchanged(Exception):
    """Raised inside the edit builder when, under the lock, the review changes nothing."""


def _review_ops(state: dict, measured: list[FrameQuality]) -> list[dict]:
    """The edits that put the review's flags into ``state`` (statuses, overrides and other flags kept)."""
    owned = set(REVIEW_FLAGS)
    ops = []
    for quality in measured:
        by_object = {q.object_id: q.flags for q in quality.objects}
        for object_id, obj in state["objects"].items():
            entry = obj["frames"].get(quality.frame_id)
            new_flags = set(by_object.get(object_id, ()))
            old_flags = set(entry["flags"]) if entry is not None else set()
            flags = sorted((old_flags - owned) | new_flags)
            if flags == sorted(old_flags) or (entry is None and not flags):
                continue
            value = {"flags": flags, "status": "unreviewed"} if entry is None else {**entry, "flags": flags}
            ops.append({"op": "set_object_frame", "id": object_id, "frame": quality.frame_id, "value": value})
        entry = state["frames"].get(quality.frame_id)
        old_flags = set(entry["flags"]) if entry is not None else set()
        flags = sorted((old_flags - owned) | set(quality.flags))
        if flags == sorted(old_flags) or (entry is None and not flags):
            continue
        status = entry["status"] if entry is not None else "unreviewed"
        ops.append({"op": "set_frame", "frame": quality.frame_id, "value": {"status": status, "flags": flags}})
    return ops


def review_frames(session, *, frames: list[int] | None = None, thresholds: QualityThresholds = QualityThresholds(),
                  write: bool = True, progress: Callable[[int, int], None] | None = None) -> ReviewReport:
    """Measure the labels in some frames (all by default) and store the flags (see the module docstring).

    Args:
        session: an ``AnnotationSession``.
        frames: frame indices (default: every frame).
        thresholds: see ``QualityThresholds``.
        write: store the flags in the project (one journaled edit); else only measure.
        progress: ``progress(done, total)`` per frame.
    """
    measured = measure_frames(session, frames=frames, thresholds=thresholds, progress=progress)
    edits = 0
    if write and _review_ops(session.store.state, measured):

        def build(state: dict) -> dict:
            ops = _review_ops(state, measured)
            if not ops:
                raise _Unchanged
            return {"op": "batch", "ops": ops}

        try:
            session.store.apply(build)
            edits = 1
        except _Unchanged:
            pass
    return ReviewReport(tuple(measured), edits)
