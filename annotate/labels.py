"""The annotation labels: objects with a world pose and a metric size, per-frame overrides and status.

The label state is kept as plain JSON-compatible data (dicts, lists, floats, strings), because it is
what the journal and the snapshot store and what an undo restores; the frozen dataclasses here are
read-only views of it for the code that uses the labels.

An object (``state["objects"][id]``)::

    {"id": "obj-1", "class_id": 6, "instance_name": "mug_white", "rotation": 3x3, "translation": 3,
     "size_m": 3, "mesh_path": null, "handle_visible": true, "status": "draft",
     "frames": {frame_id: {"rotation": 3x3 | null, "translation": 3 | null, "flags": [...],
                           "status": "unreviewed"}}}

``rotation``/``translation`` are the object-to-world rigid transform (the box centre and its axes in
the canonical NOCS frame convention: y up); ``size_m`` are the box's three metric extents. A frame
entry may override the pose for that frame (in world coordinates) and carries flags and a status.
Frame-level review state lives in ``state["frames"][frame_id] = {"status": ..., "flags": [...]}``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from nocs_studio.categories import CLASS_NAMES
from nocs_studio.errors import NocsError
from nocs_studio.geometry import make_transform

SCHEMA_VERSION = 1
"""Version of the labels JSON (snapshot and journal operations); bumped on incompatible changes."""

OBJECT_STATUSES = ("draft", "refined", "reviewed", "rejected")
FRAME_STATUSES = ("unreviewed", "ok", "bad")

_OBJECT_FIELDS = ("class_id", "instance_name", "rotation", "translation", "size_m", "mesh_path",
                  "handle_visible", "status")
"""Fields an ``update_object`` operation may set (``id`` and ``frames`` have their own operations)."""

_ROTATION_TOLERANCE = 1e-5


class LabelEditError(NocsError, ValueError):
    """An edit that cannot be applied to the current labels (unknown object, bad value...)."""


def empty_state() -> dict:
    """The labels of a new project: no objects, no frame state."""
    return {"objects": {}, "frames": {}, "next_object_number": 1}


def _float_list(value, shape: tuple[int, ...], name: str) -> list:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise LabelEditError(f"{name} must be numbers of shape {shape}") from error
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise LabelEditError(f"{name} must be finite numbers of shape {shape}, got shape {array.shape}")
    return array.tolist()


def normalise_rotation(value, name: str = "rotation") -> list:
    """A 3x3 proper rotation as nested lists; raises ``LabelEditError`` if it is not one."""
    rotation = np.asarray(_float_list(value, (3, 3), name))
    error = np.abs(rotation @ rotation.T - np.eye(3)).max()
    if error > _ROTATION_TOLERANCE or np.linalg.det(rotation) < 0:
        raise LabelEditError(f"{name} is not a proper rotation (orthogonality error {error:.2g})")
    return rotation.tolist()


def normalise_field(field: str, value):
    """Check and canonicalise one object field (floats as lists, ints, strings)."""
    if field == "class_id":
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 < int(value) < len(CLASS_NAMES):
            raise LabelEditError(f"class_id must be one of 1..{len(CLASS_NAMES) - 1}, got {value!r}")
        return int(value)
    if field == "instance_name":
        if not isinstance(value, str):
            raise LabelEditError(f"instance_name must be a string, got {value!r}")
        return value
    if field == "rotation":
        return normalise_rotation(value)
    if field == "translation":
        return _float_list(value, (3,), "translation")
    if field == "size_m":
        size = _float_list(value, (3,), "size_m")
        if min(size) <= 0:
            raise LabelEditError(f"size_m must be positive, got {size}")
        return size
    if field == "mesh_path":
        if value is not None and not isinstance(value, str):
            raise LabelEditError(f"mesh_path must be a string or null, got {value!r}")
        return value
    if field == "handle_visible":
        if not isinstance(value, bool):
            raise LabelEditError(f"handle_visible must be true or false, got {value!r}")
        return value
    if field == "status":
        if value not in OBJECT_STATUSES:
            raise LabelEditError(f"object status must be one of {OBJECT_STATUSES}, got {value!r}")
        return value
    raise LabelEditError(f"unknown object field {field!r} (fields: {', '.join(_OBJECT_FIELDS)})")


def _flags(value) -> list[str]:
    if not isinstance(value, (list, tuple)) or not all(isinstance(flag, str) for flag in value):
        raise LabelEditError(f"flags must be a list of strings, got {value!r}")
    return sorted(set(value))


def normalise_object_frame(value: dict) -> dict:
    """Check and canonicalise a per-frame entry of an object (pose override, flags, status)."""
    if not isinstance(value, dict):
        raise LabelEditError(f"a frame entry must be an object, got {value!r}")
    unknown = set(value) - {"rotation", "translation", "flags", "status"}
    if unknown:
        raise LabelEditError(f"unknown frame entry fields {sorted(unknown)}")
    rotation, translation = value.get("rotation"), value.get("translation")
    if (rotation is None) != (translation is None):
        raise LabelEditError("a pose override needs both rotation and translation")
    status = value.get("status", "unreviewed")
    if status not in FRAME_STATUSES:
        raise LabelEditError(f"frame status must be one of {FRAME_STATUSES}, got {status!r}")
    return {
        "rotation": None if rotation is None else normalise_rotation(rotation, "override rotation"),
        "translation": None if translation is None else _float_list(translation, (3,), "override translation"),
        "flags": _flags(value.get("flags", [])),
        "status": status,
    }


def normalise_frame_state(value: dict) -> dict:
    """Check and canonicalise a frame's review state (status and flags)."""
    if not isinstance(value, dict) or set(value) - {"status", "flags"}:
        raise LabelEditError(f"a frame state has only 'status' and 'flags', got {value!r}")
    status = value.get("status", "unreviewed")
    if status not in FRAME_STATUSES:
        raise LabelEditError(f"frame status must be one of {FRAME_STATUSES}, got {status!r}")
    return {"status": status, "flags": _flags(value.get("flags", []))}


def normalise_object(value: dict) -> dict:
    """Check and canonicalise a whole object (with defaults for the optional fields)."""
    if not isinstance(value, dict):
        raise LabelEditError(f"an object must be a JSON object, got {value!r}")
    missing = {"id", "class_id", "rotation", "translation", "size_m"} - set(value)
    if missing:
        raise LabelEditError(f"an object needs {sorted(missing)}")
    unknown = set(value) - set(_OBJECT_FIELDS) - {"id", "frames"}
    if unknown:
        raise LabelEditError(f"unknown object fields {sorted(unknown)}")
    if not isinstance(value["id"], str) or not value["id"]:
        raise LabelEditError(f"an object id must be a non-empty string, got {value['id']!r}")
    defaults = {"instance_name": "", "mesh_path": None, "handle_visible": True, "status": "draft"}
    out = {"id": value["id"]}
    for field in _OBJECT_FIELDS:
        out[field] = normalise_field(field, value.get(field, defaults.get(field)))
    frames = value.get("frames", {})
    if not isinstance(frames, dict):
        raise LabelEditError("an object's frames must be a mapping frame id -> entry")
    out["frames"] = {str(k): normalise_object_frame(v) for k, v in frames.items()}
    return out


def object_fields() -> tuple[str, ...]:
    """The fields ``update_object`` may change."""
    return _OBJECT_FIELDS


@dataclass(frozen=True)
class ObjectFrame:
    """One object's entry for one frame: optional pose override (world), flags and status."""

    world_pose: np.ndarray | None
    flags: tuple[str, ...]
    status: str


@dataclass(frozen=True)
class ObjectLabel:
    """A read-only view of a labelled object.

    Attributes:
        object_id: the store's id (``obj-N``).
        class_id: NOCS class id.
        instance_name: the instance's name (REAL ``model_name``), may be empty.
        world_pose: 4x4 rigid object-to-world transform (box centre, canonical axes).
        size_m: (3,) metric box extents along the object's x, y, z.
        mesh_path: the instance's mesh, if one was given.
        handle_visible: for mugs.
        status: one of ``OBJECT_STATUSES``.
        frames: frame id -> ``ObjectFrame``.
    """

    object_id: str
    class_id: int
    instance_name: str
    world_pose: np.ndarray
    size_m: np.ndarray
    mesh_path: str | None
    handle_visible: bool
    status: str
    frames: dict[str, ObjectFrame]

    def pose_in_frame(self, frame_id: str) -> np.ndarray:
        """The world pose for a frame: its override when there is one, else the object's pose."""
        entry = self.frames.get(frame_id)
        return entry.world_pose if entry is not None and entry.world_pose is not None else self.world_pose

    @classmethod
    def from_state(cls, obj: dict) -> ObjectLabel:
        """The view of one object dict of the label state."""
        frames = {
            frame_id: ObjectFrame(
                None if e["rotation"] is None else make_transform(np.array(e["rotation"]), np.array(e["translation"])),
                tuple(e["flags"]),
                e["status"],
            )
            for frame_id, e in obj["frames"].items()
        }
        return cls(
            obj["id"], obj["class_id"], obj["instance_name"],
            make_transform(np.array(obj["rotation"]), np.array(obj["translation"])),
            np.array(obj["size_m"]), obj["mesh_path"], obj["handle_visible"], obj["status"], frames,
        )


@dataclass(frozen=True)
class Labels:
    """A read-only view of the whole label state.

    Attributes:
        objects: object id -> ``ObjectLabel``, in creation order.
        frames: frame id -> ``{"status": ..., "flags": (...)}``.
    """

    objects: dict[str, ObjectLabel]
    frames: dict[str, dict]

    @classmethod
    def from_state(cls, state: dict) -> Labels:
        """The view of a label state."""
        return cls(
            {oid: ObjectLabel.from_state(obj) for oid, obj in state["objects"].items()},
            {fid: {"status": f["status"], "flags": tuple(f["flags"])} for fid, f in state["frames"].items()},
        )


def copy_state(state: dict) -> dict:
    """A deep copy of a label state (edits build a new state and keep the old one for undo)."""
    return copy.deepcopy(state)
