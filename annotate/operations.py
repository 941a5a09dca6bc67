"""Edit operations on the label state, each with the inverse that undoes it, and the undo history.

An operation is a JSON object with an ``op`` name:

- ``{"op": "add_object", "object": {...}}`` (inverse: ``remove_object``);
- ``{"op": "remove_object", "id": ...}`` (inverse: ``add_object`` of the removed object);
- ``{"op": "update_object", "id": ..., "fields": {...}}`` (inverse: the old values);
- ``{"op": "set_object_frame", "id": ..., "frame": ..., "value": {...} | null}``;
- ``{"op": "set_frame", "frame": ..., "value": {"status": ..., "flags": [...]} | null}``;
- ``{"op": "batch", "ops": [...]}``: several edits that undo as one step;
- ``{"op": "undo"}`` / ``{"op": "redo"}``: history steps, journaled like edits so they survive a restart.

Operations are applied in place after they are checked, so replaying a long journal costs time linear
in its length. An edit is all or nothing: a single operation checks every value before it changes
anything, and a batch takes back the operations it applied when a later one fails, whatever the
exception; values of the wrong type are refused as ``LabelEditError`` like any other bad value.
"""

from __future__ import annotations

import copy

from .labels import (
    LabelEditError,
    normalise_field,
    normalise_frame_state,
    normalise_object,
    normalise_object_frame,
)

HISTORY_OPS = ("undo", "redo")

HISTORY_LIMIT = 1000
"""Undo steps kept. Fixed, not an option: every process replaying the journal must trim the history
identically, or an ``undo`` journaled by one could find nothing to undo in another."""


_MALFORMED = (TypeError, ValueError, KeyError, IndexError, AttributeError)
"""What checking a value of the wrong type can raise (e.g. iterating a number): refused as a bad edit."""


def _object(state: dict, op: dict) -> dict:
    object_id = op.get("id")
    if not isinstance(object_id, str) or object_id not in state["objects"]:
        raise LabelEditError(f"no object {object_id!r} in the labels")
    return state["objects"][object_id]


def _object_number(object_id: str) -> int | None:
    prefix, _, number = object_id.partition("-")
    return int(number) if prefix == "obj" and number.isdigit() else None


def apply_edit(state: dict, op: dict) -> dict:
    """Apply one edit operation to ``state`` in place and return its inverse operation.

    Raises:
        LabelEditError: the operation is malformed or does not fit the state (the state is unchanged).
    """
    if not isinstance(op, dict):
        raise LabelEditError(f"an operation must be a JSON object, got {op!r}")
    try:
        return _apply_checked(state, op)
    except LabelEditError:
        raise
    except _MALFORMED as error:
        raise LabelEditError(f"malformed {op.get('op')!r} operation ({type(error).__name__}: {error})") from error


def _apply_checked(state: dict, op: dict) -> dict:
    kind = op.get("op")
    if kind == "add_object":
        obj = normalise_object(op.get("object"))
        if obj["id"] in state["objects"]:
            raise LabelEditError(f"object {obj['id']!r} already exists")
        state["objects"][obj["id"]] = obj
        number = _object_number(obj["id"])
        if number is not None:
            state["next_object_number"] = max(state["next_object_number"], number + 1)
        return {"op": "remove_object", "id": obj["id"]}
    if kind == "remove_object":
        obj = _object(state, op)
        del state["objects"][obj["id"]]
        return {"op": "add_object", "object": obj}
    if kind == "update_object":
        obj = _object(state, op)
        fields = op.get("fields")
        if not isinstance(fields, dict) or not fields:
            raise LabelEditError("update_object needs a non-empty 'fields' mapping")
        new_values = {field: normalise_field(field, value) for field, value in fields.items()}
        inverse = {"op": "update_object", "id": obj["id"], "fields": {f: copy.deepcopy(obj[f]) for f in new_values}}
        obj.update(new_values)
        return inverse
    if kind == "set_object_frame":
        obj = _object(state, op)
        frame = op.get("frame")
        if not isinstance(frame, str) or not frame:
            raise LabelEditError("set_object_frame needs a frame id")
        value = op.get("value")
        new_value = None if value is None else normalise_object_frame(value)
        inverse = {"op": "set_object_frame", "id": obj["id"], "frame": frame, "value": obj["frames"].get(frame)}
        if new_value is None:
            obj["frames"].pop(frame, None)
        else:
            obj["frames"][frame] = new_value
        return inverse
    if kind == "set_frame":
        frame = op.get("frame")
        if not isinstance(frame, str) or not frame:
            raise LabelEditError("set_frame needs a frame id")
        value = op.get("value")
        new_value = None if value is None else normalise_frame_state(value)
        inverse = {"op": "set_frame", "frame": frame, "value": state["frames"].get(frame)}
        if new_value is None:
            state["frames"].pop(frame, None)
        else:
            state["frames"][frame] = new_value
        return inverse
    if kind == "batch":
        ops = op.get("ops")
        if not isinstance(ops, list) or not ops:
            raise LabelEditError("a batch needs a non-empty list 'ops'")
        inverses: list[dict] = []
        next_number = state["next_object_number"]  # an add's inverse keeps ids unused; a rollback restores it
        try:
            for number, sub in enumerate(ops, 1):
                if isinstance(sub, dict) and sub.get("op") in HISTORY_OPS:
                    raise LabelEditError("undo/redo cannot be part of a batch")
                try:
                    inverses.append(apply_edit(state, sub))
                except LabelEditError as error:
                    raise LabelEditError(f"operation {number} of the batch: {error}") from error
        except BaseException:  # any failure, not only a refused edit: take back what was applied
            for inverse in reversed(inverses):
                apply_edit(state, inverse)
            state["next_object_number"] = next_number
            raise
        return {"op": "batch", "ops": inverses[::-1]}
    raise LabelEditError(f"unknown operation {kind!r}")


class History:
    """Linear undo/redo history of applied edits, as (edit, inverse) pairs.

    Args:
        limit: the most undo steps kept (older ones are forgotten); the store uses ``HISTORY_LIMIT``.
    """

    def __init__(self, *, limit: int = HISTORY_LIMIT):
        self.limit = limit
        self.undo_stack: list[dict] = []
        self.redo_stack: list[dict] = []

    @property
    def can_undo(self) -> bool:
        """Whether there is an edit to undo."""
        return bool(self.undo_stack)

    @property
    def can_redo(self) -> bool:
        """Whether there is an undone edit to redo."""
        return bool(self.redo_stack)

    def apply(self, state: dict, op: dict) -> None:
        """Apply an edit, an ``undo`` or a ``redo`` to ``state`` (in place) and update the history.

        Raises:
            LabelEditError: the edit does not apply, or there is nothing to undo/redo.
        """
        kind = op.get("op") if isinstance(op, dict) else None
        if kind == "undo":
            if not self.undo_stack:
                raise LabelEditError("nothing to undo")
            step = self.undo_stack[-1]
            apply_edit(state, copy.deepcopy(step["inverse"]))
            self.redo_stack.append(self.undo_stack.pop())
        elif kind == "redo":
            if not self.redo_stack:
                raise LabelEditError("nothing to redo")
            step = self.redo_stack[-1]
            apply_edit(state, copy.deepcopy(step["edit"]))
            self.undo_stack.append(self.redo_stack.pop())
        else:
            edit = copy.deepcopy(op)
            inverse = apply_edit(state, op)
            self.undo_stack.append({"edit": edit, "inverse": inverse})
            del self.undo_stack[: max(0, len(self.undo_stack) - self.limit)]
            self.redo_stack.clear()

    def to_json(self) -> dict:
        """The history as JSON data (stored in the snapshot)."""
        return {"undo": self.undo_stack, "redo": self.redo_stack}

    @classmethod
    def from_json(cls, data: dict, *, limit: int = HISTORY_LIMIT) -> History:
        """The history stored by ``to_json``."""
        history = cls(limit=limit)
        history.undo_stack = list(data["undo"])
        history.redo_stack = list(data["redo"])
        return history
