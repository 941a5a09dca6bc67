"""The project's label store: journaled edits, snapshots, undo/redo, and safe concurrent writers.

A project folder holds::

    project.json    what the project labels (the sequence path) and the schema version
    journal.jsonl   every edit, appended and fsynced before the edit is acknowledged (annotate.journal)
    labels.json     snapshot: the labels and undo history after edit N, rewritten atomically every
                    ``snapshot_every`` edits and on close
    .lock           the lock file that serialises writers (fcntl.flock)

Opening checks every line of the journal (``annotate.journal``), reads the snapshot and replays the
journal after it. A damaged snapshot is rebuilt from the whole journal (which is never truncated, so
it always holds every edit). A damaged or missing journal beside a good snapshot opens the project
read-only, with the snapshot's labels and the intact edits after it: nothing is deleted, and
``rebuild_journal`` (``nocs-studio annotate SEQ --project DIR --rebuild-journal``) moves the damaged
journal aside and starts a new one from those labels. What an opening found (a rebuilt snapshot, an
incomplete last line, a repeated last line, damage) is in ``warnings``. Every writer, in any process,
takes the exclusive lock, first applies the edits other writers appended since it last looked, then
checks and appends its own: edits are totally ordered and none is lost, and each writer sees the
others' edits (``refresh`` picks them up between edits; ``subscribe`` is told about each one). An edit
that fails in any way leaves the labels as they were, so nothing half-applied is journaled or
snapshotted.
"""

from __future__ import annotations

import copy
import fcntl
import json
import os
import shlex
import threading
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from nocs_studio.errors import DataError, NocsError
from nocs_studio.io.atomic import atomic_write_text

from .journal import RESTORE_OP, Journal, JournalTail, canonical_json, encode_entry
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


def _pose_4x4(value) -> np.ndarray:
    try:
        pose = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise LabelEditError(f"world_pose must be a 4x4 matrix of numbers ({error})") from error
    if pose.shape != (4, 4):
        raise LabelEditError(f"world_pose must be 4x4, got shape {pose.shape}")
    return pose


class ReadOnlyProjectError(LabelEditError):
    """An edit of a project opened read-only (its journal is damaged or missing)."""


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
        torn_bytes: bytes of an incomplete last journal line found on opening (skipped), 0 if none.
        duplicate_line: the journal line that repeated the one before it on opening (skipped), or None.
        read_only: why the project is open read-only (the journal's damage), or None.
    """

    def __init__(self, root: Path, *, snapshot_every: int):
        self.root = root
        self.snapshot_every = snapshot_every
        self.recovered: str | None = None
        self.torn_bytes = 0
        self.duplicate_line: int | None = None
        self.read_only: str | None = None
        self._warnings: list[str] = []
        self._journal = Journal(root / JOURNAL_FILE)
        self._state = empty_state()
        self._history = History()
        self._seq = 0
        self._offset = 0
        self._snapshot_seq = 0
        self._known_size = 0
        self._crc: int | None = 0  # CRC-32 of the journal's bytes before _offset, as checked here (None: unknown)
        self._pending: list[tuple[int, dict, bool]] = []
        self._callbacks: list[ChangeCallback] = []
        self._thread_lock = threading.RLock()
        self._lock_fd: int | None = None
        self._stale = False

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
                beyond what they can recover: a damaged journal without a good snapshot, or a
                damaged snapshot without a journal to rebuild it from.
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
                    if self.read_only is None:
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
        """Read the snapshot (or recover without it), check the whole journal and replay it after the snapshot."""
        self.recovered, self.read_only, self.torn_bytes, self.duplicate_line = None, None, 0, None
        self._warnings = []
        snapshot = self._read_snapshot()
        if snapshot is not None:
            self._state = snapshot["labels"]
            self._history = History.from_json(snapshot["history"])
            self._seq = self._snapshot_seq = snapshot["journal_seq"]
            self._offset = snapshot["journal_offset"]
        tail = self._journal.read(offset=self._offset, last_seq=self._seq, whole=True,
                                  crc=None if snapshot is None else snapshot["journal_crc"])
        self._crc = tail.crc
        damage = tail.damage
        if damage is not None and snapshot is None:
            if self.recovered is None:
                raise damage
            raise DataError(damage.path, f"{damage.problem}; and the snapshot {SNAPSHOT_FILE} cannot stand in for it: "
                            f"{self.recovered}", field=damage.field)
        try:
            self._apply_entries(tail.entries, tail.file_size, notify=False)
        except DataError as error:
            if snapshot is None:
                raise
            damage = error
        self._offset = tail.end_offset
        if self.recovered is not None and self._seq == 0:
            raise DataError(self.root / SNAPSHOT_FILE, f"{self.recovered}, and the journal holds no edits to "
                            "rebuild it from")
        if self.recovered is not None:
            self._write_snapshot()
            self._warnings.append(f"{self.root / SNAPSHOT_FILE}: {self.recovered}; rebuilt from the journal")
        self._note_tail(tail)
        if damage is not None:
            self.read_only = str(damage)
            self._warnings.append(self._read_only_warning(damage, tail))

    def _note_tail(self, tail: JournalTail) -> None:
        """Record an incomplete or a repeated last line as warnings (the store stays writable)."""
        path = self._journal.path
        self.torn_bytes, self.duplicate_line = tail.torn_bytes, tail.duplicate_line
        if tail.torn_bytes:
            zeros = ", all zero bytes as a machine crash leaves" if tail.torn_zeros else ""
            self._warnings.append(
                f"{path}: line {tail.end_line}: the last line is incomplete ({tail.torn_bytes} bytes, no newline"
                f"{zeros}), skipped: the labels hold edits up to {self._seq}. If a kill or crash cut its write short, "
                f"that one edit (number {self._seq + 1}) was never acknowledged and nothing else is lost (the next "
                "edit overwrites the line); if the file was cut short by something else, later edits are gone too")
        if tail.duplicate_line is not None:
            self._warnings.append(
                f"{path}: line {tail.duplicate_line}: repeats line {tail.duplicate_line - 1} (edit {self._seq}) byte "
                "for byte, so it is the same edit written twice: applied once, and the next edit overwrites the copy")

    def _read_only_warning(self, damage: DataError, tail: JournalTail) -> str:
        after = self._seq - self._snapshot_seq
        kept = f" and the {after} intact edits after it (up to edit {self._seq})" if after else ""
        line = getattr(damage, "line", None)
        unused = ""
        if line is not None and tail.end_line is not None and line >= tail.end_line:
            last = line + damage.lines_after
            unused = f"; line {line} is not used" if last == line else f"; lines {line}-{last} are not used"
        return (f"{damage}. The project is open read-only, with the labels of the snapshot {SNAPSHOT_FILE} (edit "
                f"{self._snapshot_seq}){kept}{unused}. To edit it again, rebuild the journal "
                f"from these labels (the damaged one is kept beside it): {self.rebuild_command}")

    @property
    def warnings(self) -> list[str]:
        """What opening the project found that the user should know (one line each), in order."""
        return list(self._warnings)

    @property
    def rebuild_command(self) -> str:
        """The command that rebuilds this project's journal from its labels (``rebuild_journal``)."""
        try:
            sequence = self.project_info().get("sequence") or "SEQ"
        except (DataError, AttributeError):
            sequence = "SEQ"
        return (f"nocs-studio annotate {shlex.quote(str(sequence))} --project {shlex.quote(str(self.root.resolve()))} "
                "--rebuild-journal")

    def _reload(self) -> None:
        """Rebuild the in-memory labels from the files; until that succeeds, every edit or look starts with it."""
        self._stale = True
        self._state, self._history = empty_state(), History()
        self._seq = self._offset = self._snapshot_seq = 0
        self._load()
        self._stale = False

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
        hint = data.get("journal_crc")  # outside the checksum: only a shortcut, a wrong one costs a line-by-line check
        valid_hint = isinstance(hint, str) and len(hint) == 8 and all(c in "0123456789abcdef" for c in hint)
        return {**body, "journal_crc": int(hint, 16) if valid_hint else None}

    def _apply_entries(self, entries: list[tuple[int, dict]], file_size: int, *, notify: bool) -> None:
        for seq, op in entries:
            if op.get("op") == RESTORE_OP:  # the first entry of a rebuilt journal: the labels after edit seq
                self._state, self._history = self._restored(seq, op)
            else:
                try:
                    self._history.apply(self._state, op)
                except LabelEditError as error:
                    raise DataError(self._journal.path, f"edit {seq} does not apply to the labels: {error}") from error
            self._seq = seq
            if notify:
                self._pending.append((seq, op, False))
        self._known_size = file_size

    def _restored(self, seq: int, op: dict) -> tuple[dict, History]:
        labels = op.get("labels")
        try:
            Labels.from_state(labels)
            int(labels["next_object_number"])
            return copy.deepcopy(labels), History.from_json(copy.deepcopy(op["history"]))
        except (TypeError, KeyError, ValueError, AttributeError) as error:
            raise DataError(self._journal.path, f"the restore entry (edit {seq}) is malformed ({error})") from error

    def _write_snapshot(self) -> None:
        body = {
            "schema_version": SCHEMA_VERSION,
            "journal_seq": self._seq,
            "journal_offset": self._offset,
            "labels": self._state,
            "history": self._history.to_json(),
        }
        data = {**body, "checksum": _snapshot_checksum(body)}
        if self._crc is not None:  # lets the next opening check the journal up to here in one pass
            data["journal_crc"] = f"{self._crc:08x}"
        atomic_write_text(self.root / SNAPSHOT_FILE, json.dumps(data))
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
        if self.read_only is not None:
            return 0  # nobody writes to a damaged journal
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
        if self._stale:  # a reload was interrupted: the labels in memory are not the files'
            self._reload()
            return
        tail = self._journal.read(offset=self._offset, last_seq=self._seq, crc=self._crc)
        if tail.damage is not None:
            raise tail.damage
        self._apply_entries(tail.entries, tail.file_size, notify=True)
        self._offset, self._crc = tail.end_offset, tail.crc

    # -- editing --------------------------------------------------------------------------------

    def apply(self, op: dict | Callable[[dict], dict]) -> int:
        """Check an operation, journal it (flushed and fsynced) and apply it.

        Args:
            op: an operation (``annotate.operations``), or a function building one from the current
                label state (called under the lock, after the other writers' edits are applied; it
                must not change the state it is given).

        Returns:
            The edit's sequence number; when this returns the edit is durable.

        Raises:
            LabelEditError: the operation does not apply (nothing is written, the labels are unchanged).
            ReadOnlyProjectError: the project is open read-only (see ``read_only``).
        """
        with self._locked(exclusive=True):
            if self._stale:
                self._reload()
            if self.read_only is not None:
                raise ReadOnlyProjectError(f"{self.root}: the project is open read-only ({self.read_only}); "
                                           f"rebuild its journal first: {self.rebuild_command}")
            self._catch_up()
            try:
                if callable(op):
                    op = op(self._state)
                try:
                    op = json.loads(canonical_json(_json_data(op)))
                except (TypeError, ValueError) as error:  # not JSON data, or NaN / infinity
                    raise LabelEditError(f"the operation is not valid JSON data: {error}") from error
                self._history.apply(self._state, op)  # a refused edit (LabelEditError) changes nothing
            except LabelEditError:
                raise
            except BaseException:
                self._reload()  # anything else may have left a half-applied edit: back to what is on disk
                raise
            seq = self._seq + 1
            line = encode_entry(seq, op)
            try:
                self._offset = self._known_size = self._journal.append_line(line, at_offset=self._offset)
                self._crc = None if self._crc is None else zlib.crc32(line, self._crc)
            except BaseException:
                self._reload()  # the edit is not durable: go back to what is on disk
                raise
            self._seq = seq
            self._pending.append((seq, op, True))
            if seq - self._snapshot_seq >= self.snapshot_every:
                self._write_snapshot()
        self._dispatch()
        return seq

    def rebuild_journal(self) -> str:
        """Replace a damaged or missing journal by one holding the labels loaded (a read-only project's).

        The damaged journal is moved aside (``journal.jsonl.damaged-N``), a snapshot of the labels is
        written, then a new journal whose one ``restore`` entry holds the same labels and undo
        history, numbered as the last edit loaded. A kill between the steps leaves a project that
        opens read-only again (journal missing, snapshot good), so the rebuild can simply be rerun.

        Returns:
            One line saying what was done.

        Raises:
            NocsError: the journal is intact (nothing to rebuild).
        """
        with self._locked(exclusive=True):
            self._reload()  # what is on disk now, under the lock
            path = self._journal.path
            if self.read_only is None:
                raise NocsError(f"{path}: the journal is intact (edits up to {self._seq}): nothing to rebuild")
            aside = None
            if path.exists():
                number = 1
                while path.with_name(f"{path.name}.damaged-{number}").exists():
                    number += 1
                aside = path.with_name(f"{path.name}.damaged-{number}")
                os.replace(path, aside)
            line = encode_entry(self._seq, {"op": RESTORE_OP, "labels": self._state,
                                            "history": self._history.to_json()})
            self._offset = self._known_size = len(line)
            self._crc = zlib.crc32(line)
            self._write_snapshot()  # first: see the docstring
            self._journal.replace_with_restore(line)
            self.read_only, self._warnings = None, []
        kept = f"; the damaged journal is kept as {aside.name}" if aside is not None else ""
        return (f"{path}: rebuilt from the labels up to edit {self._seq} ({len(self._state['objects'])} objects, "
                f"undo history kept){kept}; the project is editable again")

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
        world_pose = _pose_4x4(world_pose)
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
            pose = _pose_4x4(fields.pop("world_pose"))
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
        value: dict = {"flags": flags, "status": status}
        if world_pose is not None:
            pose = _pose_4x4(world_pose)
            value.update(rotation=pose[:3, :3], translation=pose[:3, 3])
        return self.apply({"op": "set_object_frame", "id": object_id, "frame": frame_id, "value": value})

    def clear_object_frame(self, object_id: str, frame_id: str) -> int:
        """Remove an object's entry for one frame (its pose falls back to the object's)."""
        return self.apply({"op": "set_object_frame", "id": object_id, "frame": frame_id, "value": None})

    def set_frame_status(self, frame_id: str, *, status: str, flags: tuple[str, ...] = ()) -> int:
        """Set a frame's review status and flags."""
        return self.apply({"op": "set_frame", "frame": frame_id, "value": {"status": status, "flags": flags}})

    def undo(self) -> int:
        """Undo the latest edit not yet undone (of any writer); journaled, so it survives a restart."""
        return self.apply({"op": "undo"})

    def redo(self) -> int:
        """Redo the latest undone edit."""
        return self.apply({"op": "redo"})


def rebuild_journal(project_dir: str | os.PathLike) -> str:
    """Rebuild the damaged or missing journal of the project in ``project_dir`` (``LabelStore.rebuild_journal``)."""
    with LabelStore.open(project_dir, create=False) as store:
        return store.rebuild_journal()
