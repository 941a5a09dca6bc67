"""The project's label store: journaled edits, snapshots, undo/redo, and safe concurrent writers.

A project folder holds::

    project.json    what the project labels (the sequence path) and the schema version
    journal.jsonl   every edit, appended and fsynced before the edit is acknowledged (annotate.journal)
    labels.json     snapshot: the labels and undo history after edit N, rewritten atomically every
                    ``snapshot_every`` edits and on close
    .lock           the lock file that serialises writers (fcntl.flock)

Opening reads the snapshot and replays the journal after it. A damaged snapshot is rebuilt from the
whole journal (which is never truncated, so it always holds every edit). Every writer, in any process,
takes the exclusive lock, first applies the edits other writers appended since it last looked, then
checks and appends its own: edits are totally ordered and none is lost, and each writer sees the
others' edits (``refresh`` picks them up between edits; ``subscribe`` is told about each one).
"""

from __future__ import annotations

import copy
import fcntl
import json
import os
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from nocs_studio.errors import DataError
from nocs_studio.io.atomic import atomic_write_text

from .journal import Journal, canonical_json
from .labels import SCHEMA_VERSION, LabelEditError, Labels, empty_state
from .operations import History

PROJECT_FILE = "project.json"
JOURNAL_FILE = "journal.jsonl"
SNAPSHOT_FILE = "labels.json"
LOCK_FILE = ".lock"

ChangeCallback = Callable[[int, dict, bool], None]
"""Called as ``callback(seq, op, local)`` after each edit is applied (``local``: made by this store)."""


def _json_data(value):
    """``value`` with numpy arrays and scalars turned into plain JSON data."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _json_data(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_data(v) for v in value]
    return value


def _snapshot_checksum(body: dict) -> str:
    import hashlib

    return hashlib.sha256(canonical_json(body).encode("utf-8")).hexdigest()


class LabelStore:
    """The labels of one annotation project, every edit journaled.

    Use ``LabelStore.open``; edits (``add_object``, ``update_object``, ..., ``undo``, ``redo``, or
    ``apply`` with an operation from ``annotate.operations``) return once the edit is on disk.

    Attributes:
        root: the project folder.
        recovered: why the snapshot was rebuilt from the journal on opening, or None.
        torn_bytes: bytes of a torn last journal line found on opening (dropped), 0 if none.
    """

    def __init__(self, root: Path, *, snapshot_every: int):
        self.root = root
        self.snapshot_every = snapshot_every
        self.recovered: str | None = None
        self.torn_bytes = 0
        self._journal = Journal(root / JOURNAL_FILE)
        self._state = empty_state()
        self._history = History()
        self._seq = 0
        self._offset = 0
        self._snapshot_seq = 0
        self._known_size = 0
        self._pending: list[tuple[int, dict, bool]] = []
        self._callbacks: list[ChangeCallback] = []
        self._thread_lock = threading.RLock()
        self._lock_fd: int | None = None

    # -- opening and closing ------------------------------------------------------------------

    @classmethod
    def open(
        cls,
        project_dir: str | os.PathLike,
        *,
        sequence: str | os.PathLike | None = None,
        create: bool = True,
        snapshot_every: int = 50,
    ) -> LabelStore:
        """Open (or create) the project in ``project_dir``.

        Args:
            project_dir: the project folder.
            sequence: the sequence the project labels, recorded when the project is created.
            create: create the project when the folder holds none.
            snapshot_every: rewrite the snapshot after this many edits.

        Raises:
            DataError: the folder holds no project (and ``create`` is false), or its files are damaged
                beyond what the journal can recover.
        """
        root = Path(project_dir)
        if snapshot_every < 1:
            raise ValueError("snapshot_every must be at least 1")
        if not (root / PROJECT_FILE).is_file():
            if not create:
                raise DataError(root, "not an annotation project (no project.json)")
            if root.exists() and not root.is_dir():
                raise DataError(root, "is not a folder")
            root.mkdir(parents=True, exist_ok=True)
        store = cls(root, snapshot_every=snapshot_every)
        store._lock_fd = os.open(root / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            with store._locked(exclusive=True):
                if not (root / PROJECT_FILE).is_file():
                    meta = {"schema_version": SCHEMA_VERSION,
                            "sequence": None if sequence is None else os.fspath(sequence)}
                    atomic_write_text(root / PROJECT_FILE, json.dumps(meta, indent=2) + "\n")
                store._load()
        except BaseException:
            store._close_lock()
            raise
        return store

    def close(self) -> None:
        """Write a final snapshot (when there are edits since the last one) and release the files."""
        with self._thread_lock:
            if self._lock_fd is None:
                return
            try:
                with self._locked(exclusive=True):
                    self._catch_up()
                    if self._seq != self._snapshot_seq:
                        self._write_snapshot()
            finally:
                self._close_lock()
            self._dispatch()

    def __enter__(self) -> LabelStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _close_lock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    @contextmanager
    def _locked(self, *, exclusive: bool) -> Iterator[None]:
        if self._lock_fd is None:
            raise LabelEditError(f"the project {self.root} is closed")
        with self._thread_lock:
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
            try:
                yield
            finally:
                fcntl.flock(self._lock_fd, fcntl.LOCK_UN)

    def _load(self) -> None:
        """Read the snapshot (or recover without it) and replay the journal after it."""
        snapshot = self._read_snapshot()
        if snapshot is not None:
            self._state = snapshot["labels"]
            self._history = History.from_json(snapshot["history"])
            self._seq = self._snapshot_seq = snapshot["journal_seq"]
            self._offset = snapshot["journal_offset"]
            self._check_snapshot_offset()
        tail = self._journal.read(offset=self._offset, last_seq=self._seq)
        self.torn_bytes = tail.torn_bytes
        self._apply_entries(tail.entries, tail.end_offset + tail.torn_bytes, notify=False)
        self._offset = tail.end_offset
        if self.recovered is not None and self._seq == 0:
            raise DataError(self.root / SNAPSHOT_FILE, f"{self.recovered}, and the journal holds no edits to "
                            "rebuild it from")
        if self.recovered is not None:
            self._write_snapshot()

    def _reload(self) -> None:
        self._state, self._history = empty_state(), History()
        self._seq = self._offset = self._snapshot_seq = 0
        self._load()

    def _read_snapshot(self) -> dict | None:
        path = self.root / SNAPSHOT_FILE
        if not path.exists():
            return None
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            body = {k: data[k] for k in ("schema_version", "journal_seq", "journal_offset", "labels", "history")}
            valid = data["checksum"] == _snapshot_checksum(body)
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, TypeError, KeyError) as error:
            self.recovered = f"the snapshot is unreadable ({type(error).__name__})"
            return None
        if not valid:
            self.recovered = "the snapshot's checksum does not match its content"
            return None
        if body["schema_version"] > SCHEMA_VERSION:
            raise DataError(path, f"labels schema version {body['schema_version']} is newer than this tool's "
                            f"({SCHEMA_VERSION}); update nocs-studio", field="schema_version")
        return body

    def _check_snapshot_offset(self) -> None:
        path = self._journal.path
        size = path.stat().st_size if path.exists() else 0
        boundary_ok = self._offset == 0
        if 0 < self._offset <= size:
            with open(path, "rb") as f:
                f.seek(self._offset - 1)
                boundary_ok = f.read(1) == b"\n"
        if not boundary_ok:
            raise DataError(path, f"the journal is shorter than the snapshot {SNAPSHOT_FILE} says (it records "
                            f"edits up to {self._seq}); the journal was truncated or replaced")

    def _apply_entries(self, entries: list[tuple[int, dict]], file_size: int, *, notify: bool) -> None:
        for seq, op in entries:
            try:
                self._history.apply(self._state, op)
            except LabelEditError as error:
                raise DataError(self._journal.path, f"edit {seq} does not apply to the labels: {error}") from error
            self._seq = seq
            if notify:
                self._pending.append((seq, op, False))
        self._known_size = file_size

    def _write_snapshot(self) -> None:
        body = {
            "schema_version": SCHEMA_VERSION,
            "journal_seq": self._seq,
            "journal_offset": self._offset,
            "labels": self._state,
            "history": self._history.to_json(),
        }
        atomic_write_text(self.root / SNAPSHOT_FILE, json.dumps({**body, "checksum": _snapshot_checksum(body)}))
        self._snapshot_seq = self._seq

    # -- reading --------------------------------------------------------------------------------

    @property
    def version(self) -> int:
        """The number of the last edit applied here (grows with every edit from any writer)."""
        return self._seq

    @property
    def state(self) -> dict:
        """A copy of the label state as JSON data (see ``annotate.labels``)."""
        with self._thread_lock:
            return copy.deepcopy(self._state)

    @property
    def labels(self) -> Labels:
        """A read-only view of the current labels."""
        with self._thread_lock:
            return Labels.from_state(self._state)

    @property
    def can_undo(self) -> bool:
        """Whether an ``undo`` would change something (as of the last edit seen here)."""
        return self._history.can_undo

    @property
    def can_redo(self) -> bool:
        """Whether a ``redo`` would change something (as of the last edit seen here)."""
        return self._history.can_redo

    def project_info(self) -> dict:
        """The contents of ``project.json`` (schema version, sequence path).

        Raises:
            DataError: the file is unreadable.
        """
        path = self.root / PROJECT_FILE
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise DataError(path, f"unreadable project file ({error})") from error

    def has_news(self) -> bool:
        """Whether another writer appended edits since this store last looked (a cheap stat)."""
        path = self._journal.path
        return (path.stat().st_size if path.exists() else 0) != self._known_size

    def refresh(self) -> int:
        """Apply the edits other writers made since the last look; returns how many there were."""
        with self._locked(exclusive=False):
            before = self._seq
            self._catch_up()
        self._dispatch()
        return self._seq - before

    def subscribe(self, callback: ChangeCallback) -> Callable[[], None]:
        """Call ``callback(seq, op, local)`` after every edit applied here; returns the unsubscriber."""
        self._callbacks.append(callback)
        return lambda: self._callbacks.remove(callback)

    def _dispatch(self) -> None:
        """Tell the subscribers about the edits applied, outside the lock (they may edit in turn)."""
        while self._pending:
            seq, op, local = self._pending.pop(0)
            for callback in list(self._callbacks):
                callback(seq, op, local)

    def _catch_up(self) -> None:
        tail = self._journal.read(offset=self._offset, last_seq=self._seq)
        self._apply_entries(tail.entries, tail.end_offset + tail.torn_bytes, notify=True)
        self._offset = tail.end_offset

    # -- editing --------------------------------------------------------------------------------

    def apply(self, op: dict | Callable[[dict], dict]) -> int:
        """Check an operation, journal it (flushed and fsynced) and apply it.

        Args:
            op: an operation (``annotate.operations``), or a function building one from the current
                label state (called under the lock, after the other writers' edits are applied).

        Returns:
            The edit's sequence number; when this returns the edit is durable.

        Raises:
            LabelEditError: the operation does not apply (nothing is written).
        """
        with self._locked(exclusive=True):
            self._catch_up()
            if callable(op):
                op = op(self._state)
            try:
                op = json.loads(canonical_json(_json_data(op)))
            except (TypeError, ValueError) as error:  # not JSON data, or NaN / infinity
                raise LabelEditError(f"the operation is not valid JSON data: {error}") from error
            self._history.apply(self._state, op)  # raises, changing nothing, when the edit does not apply
            seq = self._seq + 1
            try:
                self._offset = self._known_size = self._journal.append(seq, op, at_offset=self._offset)
            except BaseException:
                self._reload()  # the edit is not durable: go back to what is on disk
                raise
            self._seq = seq
            self._pending.append((seq, op, True))
            if seq - self._snapshot_seq >= self.snapshot_every:
                self._write_snapshot()
        self._dispatch()
        return seq

    def add_object(
        self,
        *,
        class_id: int,
        world_pose: np.ndarray,
        size_m: np.ndarray,
        instance_name: str = "",
        mesh_path: str | None = None,
        handle_visible: bool = True,
        status: str = "draft",
    ) -> str:
        """Add an object with a 4x4 rigid object-to-world pose and metric size; returns its new id."""
        world_pose = np.asarray(world_pose, dtype=np.float64)
        if world_pose.shape != (4, 4):
            raise LabelEditError(f"world_pose must be 4x4, got shape {world_pose.shape}")
        fields = {"class_id": class_id, "instance_name": instance_name, "rotation": world_pose[:3, :3],
                  "translation": world_pose[:3, 3], "size_m": size_m, "mesh_path": mesh_path,
                  "handle_visible": handle_visible, "status": status}
        new_id: list[str] = []

        def build(state: dict) -> dict:
            new_id.append(f"obj-{state['next_object_number']}")
            return {"op": "add_object", "object": {"id": new_id[-1], **fields}}

        self.apply(build)
        return new_id[-1]

    def update_object(self, object_id: str, **fields) -> int:
        """Change fields of an object (``class_id``, ``size_m``, ``status``...; ``world_pose`` as 4x4)."""
        if "world_pose" in fields:
            pose = np.asarray(fields.pop("world_pose"), dtype=np.float64)
            fields["rotation"], fields["translation"] = pose[:3, :3], pose[:3, 3]
        return self.apply({"op": "update_object", "id": object_id, "fields": fields})

    def remove_object(self, object_id: str) -> int:
        """Delete an object (undo restores it with its per-frame entries)."""
        return self.apply({"op": "remove_object", "id": object_id})

    def set_object_frame(
        self,
        object_id: str,
        frame_id: str,
        *,
        world_pose: np.ndarray | None = None,
        flags: tuple[str, ...] = (),
        status: str = "unreviewed",
    ) -> int:
        """Set an object's entry for one frame: a pose override (4x4 world), flags and status."""
        value: dict = {"flags": list(flags), "status": status}
        if world_pose is not None:
            pose = np.asarray(world_pose, dtype=np.float64)
            value.update(rotation=pose[:3, :3], translation=pose[:3, 3])
        return self.apply({"op": "set_object_frame", "id": object_id, "frame": frame_id, "value": value})

    def clear_object_frame(self, object_id: str, frame_id: str) -> int:
        """Remove an object's entry for one frame (its pose falls back to the object's)."""
        return self.apply({"op": "set_object_frame", "id": object_id, "frame": frame_id, "value": None})

    def set_frame_status(self, frame_id: str, *, status: str, flags: tuple[str, ...] = ()) -> int:
        """Set a frame's review status and flags."""
        return self.apply({"op": "set_frame", "frame": frame_id, "value": {"status": status, "flags": list(flags)}})

    def undo(self) -> int:
        """Undo the latest edit not yet undone (of any writer); journaled, so it survives a restart."""
        return self.apply({"op": "undo"})

    def redo(self) -> int:
        """Redo the latest undone edit."""
        return self.apply({"op": "redo"})
