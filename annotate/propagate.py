"""Propagation of the labels to every frame: world poses through the camera poses, then rendering.

An object's label is one world pose (``ObjectLabel.world_pose``); a frame may override it
(``ObjectLabel.pose_in_frame``). Frames without overrides share one ``LabelRenderer`` (one scene);
a frame with an override gets a renderer of its own.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from nocs_studio.categories import class_name
from nocs_studio.frames import Frame, Sequence

from .labels import Labels, ObjectLabel
from .object_model import ObjectModel, category_template, load_scan
from .render_labels import LabelObject, LabelRenderer, RenderedLabels


def object_model(label: ObjectLabel, *, base_dir=None) -> ObjectModel:
    """The model of a labelled object: its mesh when it has one (relative paths from ``base_dir``), else the template."""
    from pathlib import Path

    if label.mesh_path:
        path = Path(label.mesh_path)
        if base_dir is not None and not path.is_absolute():
            path = Path(base_dir) / path
        return load_scan(path, class_id=label.class_id, expected_size_m=label.size_m)
    return category_template(label.class_id, label.size_m)


def label_objects(labels: Labels, *, models: dict[str, ObjectModel] | None = None, base_dir=None,
                  include_rejected: bool = False) -> list[LabelObject]:
    """The labelled objects to render, instance ids 1, 2, ... in creation order.

    Args:
        labels: the project's labels.
        models: object id -> model, for models already loaded (others are loaded / built).
        base_dir: the folder relative mesh paths start from.
        include_rejected: also render objects whose status is ``rejected``.
    """
    out = []
    for label in labels.objects.values():
        if label.status == "rejected" and not include_rejected:
            continue
        model = (models or {}).get(label.object_id) or object_model(label, base_dir=base_dir)
        name = label.instance_name or f"{class_name(label.class_id)}_{label.object_id}"
        out.append(LabelObject(len(out) + 1, label.class_id, model, label.world_pose, name))
    return out


def propagate(
    objects: list[LabelObject],
    sequence: Sequence,
    camera_to_world: np.ndarray,
    *,
    labels: Labels | None = None,
    occlude: bool = True,
) -> Iterator[tuple[int, Frame, RenderedLabels]]:
    """Render the objects' labels into every frame of the sequence.

    Args:
        objects: from ``label_objects`` (their ``name`` ties them to ``labels`` for overrides).
        sequence: the frames (their measured depth occludes the objects).
        camera_to_world: (N, 4, 4) the camera poses (``Reconstruction.camera_to_world``).
        labels: the labels whose per-frame pose overrides apply (None: no overrides).
        occlude: test the rendered surfaces against the frames' measured depth.

    Yields:
        ``(index, frame, rendered labels)`` per frame, in order.
    """
    if not objects:
        raise ValueError("no objects to propagate: add an object first")
    intrinsics = sequence[0].intrinsics
    shared = LabelRenderer(objects, intrinsics)
    by_label = {}
    if labels is not None:
        names = {o.name: o for o in objects}
        for label in labels.objects.values():
            name = label.instance_name or f"{class_name(label.class_id)}_{label.object_id}"
            if name in names:
                by_label[name] = label
    for index, frame in enumerate(sequence):
        renderer = shared
        frame_id = sequence.frame_ids[index]
        overridden = [replace(o, world_pose=by_label[o.name].pose_in_frame(frame_id))
                      if o.name in by_label and by_label[o.name].frames.get(frame_id) is not None
                      and by_label[o.name].frames[frame_id].world_pose is not None else o for o in objects]
        if any(a is not b for a, b in zip(overridden, objects)):
            renderer = LabelRenderer(overridden, intrinsics)
        yield index, frame, renderer.render(camera_to_world[index], measured_depth_m=frame.depth_m if occlude else None)
