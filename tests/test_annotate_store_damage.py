"""The label store under failing edits and damaged files: nothing half-applied, no damage dropped silently.

Each damage case of the journal has its test: an incomplete last line (a kill, a crash, or a file cut
short), a complete last line with a bad checksum, a flipped byte before the snapshot's offset, a
deleted journal, a repeated last line. With a good snapshot a damaged journal opens read-only and
``rebuild_journal`` makes the project editable again; the kill test runs writers whose batches fail
halfway and checks that every acknowledged edit is there and that the journal replays to the labels.
"""

from __future__ import annotations

import json
import os
import random
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import annotate
from annotate import LabelEditError, LabelStore
from annotate.journal import Journal, encode_entry
from annotate.store import ReadOnlyProjectError, rebuild_journal
from nocs_studio.cli import main
from nocs_studio.errors import DataError, NocsError


def _add(store: LabelStore, name: str) -> str:
    return store.add_object(class_id=2, world_pose=np.eye(4), size_m=[0.2, 0.1, 0.2], instance_name=name)


def _project(path: Path, edits: int, *, snapshot_every: int = 50, close: bool = True) -> LabelStore:
    """A project with ``edits`` added objects ``o0``...; ``close=False`` leaves it as a killed writer does."""
    store = LabelStore.open(path, snapshot_every=snapshot_every)
    for i in range(edits):
        _add(store, f"o{i}")
    if close:
        store.close()
    else:
        store._close_lock()  # no final snapshot: the snapshot is the one of the last multiple of snapshot_every
    return store


def _lines(project: Path) -> list[bytes]:
    return (project / "journal.jsonl").read_bytes().splitlines(keepends=True)


def _names(store: LabelStore) -> list[str]:
    return sorted((o.instance_name for o in store.labels.objects.values()), key=lambda n: int(n[1:]))


def _replayed(project: Path) -> dict:
    """The labels that a replay of the whole journal (no snapshot) gives, without changing the project."""
    snapshot = project / "labels.json"
    saved = snapshot.read_bytes()
    snapshot.unlink()
    try:
        with LabelStore.open(project) as store:
            return store.state
    finally:
        snapshot.write_bytes(saved)


# -- failing edits leave nothing half-applied ----------------------------------------------------------

@pytest.mark.parametrize("bad, message", [
    ({"op": "set_frame", "frame": "f1", "value": {"flags": 5}}, "flags must be a list of strings, got 5"),
    ({"op": "set_frame", "frame": "f1", "value": {"status": ["ok"]}}, "frame status must be one of"),
    ({"op": "remove_object", "id": ["obj-1"]}, "no object"),
    ({"op": "update_object", "id": "obj-1", "fields": {"size_m": {"x": 1}}}, "size_m must be numbers"),
    ({"op": "set_object_frame", "id": "obj-1", "frame": "f1", "value": {"flags": None}}, "flags must be a list"),
    ({"op": "add_object", "object": {"id": 7, "class_id": 1, "rotation": np.eye(3).tolist(), "translation": [0, 0, 0],
                                     "size_m": [1, 1, 1]}}, "object id must be a non-empty string"),
])
def test_a_batch_failing_halfway_on_a_wrong_type_changes_and_writes_nothing(tmp_path, bad, message):
    project = tmp_path / "p"
    with LabelStore.open(project) as store:
        _add(store, "o0")
        before, size = store.state, (project / "journal.jsonl").stat().st_size
        new = {"id": "obj-50", "class_id": 1, "rotation": np.eye(3).tolist(), "translation": [0, 0, 0],
               "size_m": [1, 1, 1]}
        batch = {"op": "batch", "ops": [{"op": "add_object", "object": new},
                                       {"op": "update_object", "id": "obj-1", "fields": {"status": "reviewed"}}, bad]}
        with pytest.raises(LabelEditError, match=rf"operation 3 of the batch: .*{message}"):
            store.apply(batch)
        assert store.state == before and (project / "journal.jsonl").stat().st_size == size
        with pytest.raises(LabelEditError, match="no object 'obj-50'"):  # the batch's first op is not applied
            store.update_object("obj-50", status="reviewed")
        _add(store, "o1")
        expected = store.state
    assert _replayed(project) == expected


def test_edit_helpers_refuse_wrong_types_as_edit_errors(tmp_path):
    with LabelStore.open(tmp_path / "p") as store:
        oid = _add(store, "o0")
        for edit in (lambda: store.set_object_frame(oid, "f1", flags=5),
                     lambda: store.set_object_frame(oid, "f1", flags="occluded"),
                     lambda: store.set_frame_status("f1", status="ok", flags=5),
                     lambda: store.update_object(oid, world_pose=np.eye(3)),
                     lambda: store.set_object_frame(oid, "f1", world_pose="identity")):
            with pytest.raises(LabelEditError):
                edit()
        assert store.version == 1 and store.labels.objects[oid].frames == {} and store.labels.frames == {}


def test_an_unexpected_exception_halfway_through_a_batch_is_rolled_back(tmp_path, monkeypatch):
    import annotate.operations as operations

    real = operations.normalise_frame_state

    def boom(value):
        if value.get("flags") == ["boom"]:
            raise RuntimeError("injected failure")
        return real(value)

    monkeypatch.setattr(operations, "normalise_frame_state", boom)
    project = tmp_path / "p"
    with LabelStore.open(project) as store:
        oid = _add(store, "o0")
        before = store.state
        with pytest.raises(RuntimeError, match="injected"):
            store.apply({"op": "batch", "ops": [{"op": "remove_object", "id": oid},
                                               {"op": "set_frame", "frame": "f", "value": {"flags": ["boom"]}}]})
        assert store.state == before and store.version == 1
        store.update_object(oid, status="reviewed")  # builds on the labels as they were
        expected = store.state
    assert _replayed(project) == expected


def test_any_exception_after_the_labels_changed_restores_them_from_disk(tmp_path, monkeypatch):
    """Even a failure that the operations cannot take back (here: after the edit applied) leaves no trace."""
    from annotate.operations import History

    project = tmp_path / "p"
    with LabelStore.open(project, snapshot_every=2) as store:
        for i in range(3):
            _add(store, f"o{i}")
        before = store.state
        real = History.apply
        failures = [2]

        def apply_then_fail(self, state, op):
            real(self, state, op)
            if failures[0]:  # the edit, then the reload's replay of edit 3: an interrupted reload too
                failures[0] -= 1
                raise KeyboardInterrupt

        monkeypatch.setattr(History, "apply", apply_then_fail)
        with pytest.raises(KeyboardInterrupt):
            store.remove_object("obj-1")
        store.refresh()  # a look after the interrupted reload reloads first
        assert store.state == before and store.can_undo

        def mutating_builder(state):  # a builder that breaks its contract, then fails
            state["objects"].clear()
            raise ValueError("builder bug")

        with pytest.raises(ValueError, match="builder bug"):
            store.apply(mutating_builder)
        assert store.state == before
        store.undo()
        monkeypatch.setattr(History, "apply", real)
        expected = store.state
    assert _replayed(project) == expected and len(expected["objects"]) == 2


# -- damage cases --------------------------------------------------------------------------------------

def test_a_journal_cut_mid_line_after_the_snapshot_warns_with_the_line_and_bytes(tmp_path):
    project = tmp_path / "p"
    _project(project, 99, close=False)  # snapshot at edit 50, 49 edits after it in the journal only
    lines = _lines(project)
    (project / "journal.jsonl").write_bytes(b"".join(lines[:50]) + lines[50][:40])
    with LabelStore.open(project) as store:
        assert store.version == 50 and store.torn_bytes == 40 and store.read_only is None
        [warning] = store.warnings
        assert "journal.jsonl: line 51: the last line is incomplete (40 bytes, no newline)" in warning
        assert "edits up to 50" in warning and "edit (number 51)" in warning
        _add(store, "after")  # writable: the next edit overwrites the incomplete line
    with LabelStore.open(project) as store:
        assert store.warnings == [] and store.version == 51


def test_a_complete_last_line_with_a_bad_checksum_is_damage_not_a_torn_write(tmp_path):
    project = tmp_path / "p"
    _project(project, 99, close=False)
    lines = _lines(project)
    lines[-1] = lines[-1].replace(b'"o98"', b'"oXX"')
    (project / "journal.jsonl").write_bytes(b"".join(lines))
    with LabelStore.open(project) as store:  # the snapshot stands in: read-only, with the intact edits after it
        assert store.read_only is not None and "line 99: damaged entry" in store.read_only
        assert store.version == 98 and _names(store) == [f"o{i}" for i in range(98)]
        [warning] = store.warnings
        assert "line 99 is not used" in warning and "--rebuild-journal" in warning
    (project / "labels.json").unlink()
    with pytest.raises(DataError, match=r"journal.jsonl: line 99: damaged entry .* the line is complete"):
        LabelStore.open(project)  # without a snapshot nothing can stand in for the journal


def test_a_flipped_byte_before_the_snapshot_offset_is_found_while_the_snapshot_is_there(tmp_path):
    project = tmp_path / "p"
    _project(project, 12, snapshot_every=10, close=False)  # snapshot at 10, edits 11 and 12 after it
    journal = project / "journal.jsonl"
    data = bytearray(journal.read_bytes())
    data[data.index(b'"o3"') + 2] ^= 0x01  # o3 -> o2 in line 4
    journal.write_bytes(bytes(data))
    snapshot = (project / "labels.json").read_bytes()
    with LabelStore.open(project) as store:
        assert store.read_only.endswith("journal.jsonl: line 4: damaged entry (its checksum or JSON does not match)")
        assert store.version == 12 and _names(store) == [f"o{i}" for i in range(12)]  # snapshot + intact tail
        with pytest.raises(ReadOnlyProjectError, match="read-only .* --rebuild-journal"):
            _add(store, "refused")
        with pytest.raises(ReadOnlyProjectError):
            store.undo()
    # nothing was written or deleted
    assert journal.read_bytes() == bytes(data) and (project / "labels.json").read_bytes() == snapshot
    assert sorted(p.name for p in project.iterdir()) == [".lock", "journal.jsonl", "labels.json", "project.json"]


def test_the_snapshots_journal_checksum_is_a_shortcut_only(tmp_path):
    """A wrong recorded checksum costs a line-by-line check; damage made while a writer is open is still found."""
    project = tmp_path / "p"
    _project(project, 12, snapshot_every=5)
    snapshot = project / "labels.json"
    data = json.loads(snapshot.read_text())
    assert len(data["journal_crc"]) == 8
    for hint in ("00000000", 7, None):
        snapshot.write_text(json.dumps({**data, "journal_crc": hint}))
        with LabelStore.open(project) as store:
            assert store.warnings == [] and store.version == 12
    store = LabelStore.open(project, snapshot_every=5)
    journal = project / "journal.jsonl"
    damaged = bytearray(journal.read_bytes())
    damaged[damaged.index(b'"o1"') + 2] ^= 0x01  # flipped while the writer is open, in bytes it already checked
    journal.write_bytes(bytes(damaged))
    for i in range(12, 15):
        _add(store, f"o{i}")  # writes the snapshot of edit 15, with the checksum of the bytes as it checked them
    store.close()
    with LabelStore.open(project) as store:
        assert "line 2: damaged entry" in store.read_only and store.version == 15


def test_a_deleted_journal_opens_read_only_and_is_rebuilt_from_the_snapshot(tmp_path):
    project = tmp_path / "p"
    with LabelStore.open(project, sequence="/data/scene_1") as store:
        for i in range(5):
            _add(store, f"o{i}")
        store.undo()
        expected = store.state
    (project / "journal.jsonl").unlink()
    with LabelStore.open(project) as store:
        assert store.state == expected and store.read_only is not None
        assert store.warnings[0].endswith(f"nocs-studio annotate /data/scene_1 --project {project.resolve()} "
                                          "--rebuild-journal")
        assert "journal is missing" in store.read_only
    assert "rebuilt from the labels up to edit 6 (4 objects" in rebuild_journal(project)
    with LabelStore.open(project) as store:
        assert store.warnings == [] and store.state == expected and store.version == 6
        store.redo()  # the undo history came through the rebuild
        assert len(store.labels.objects) == 5
        store.undo()
        store.undo()
        expected = store.state
    assert _replayed(project) == expected and len(expected["objects"]) == 3  # the restore entry replays
    with pytest.raises(NocsError, match="the journal is intact"):
        rebuild_journal(project)


def test_a_rebuilt_journal_keeps_the_damaged_one_and_the_intact_edits(tmp_path):
    project = tmp_path / "p"
    _project(project, 99, close=False)
    lines = _lines(project)
    damaged = b"".join(lines[:-1]) + lines[-1].replace(b'"o98"', b'"oXX"')
    (project / "journal.jsonl").write_bytes(damaged)
    message = rebuild_journal(project)
    assert "kept as journal.jsonl.damaged-1" in message
    assert (project / "journal.jsonl.damaged-1").read_bytes() == damaged
    with LabelStore.open(project) as store:
        assert store.warnings == [] and store.version == 98 and _names(store) == [f"o{i}" for i in range(98)]
        _add(store, "o98")
    seqs = [json.loads(line)["seq"] for line in _lines(project)]
    assert seqs == [98, 99]


def test_a_repeated_last_line_is_applied_once_with_a_warning_naming_it(tmp_path):
    """A byte-for-byte copy of the last line is the same edit twice (same number, same checksum): accepted."""
    project = tmp_path / "p"
    _project(project, 10)
    lines = _lines(project)
    (project / "journal.jsonl").write_bytes(b"".join(lines) + lines[-1])
    for snapshot in (True, False):
        if not snapshot:
            (project / "labels.json").unlink()
        with LabelStore.open(project) as store:
            assert store.version == 10 and store.duplicate_line == 11 and store.read_only is None
            [warning] = store.warnings
            assert "journal.jsonl: line 11: repeats line 10 (edit 10) byte for byte" in warning
            assert _names(store) == [f"o{i}" for i in range(10)]
            if not snapshot:
                _add(store, "o10")  # overwrites the copy
    assert [json.loads(line)["seq"] for line in _lines(project)] == list(range(1, 12))
    with LabelStore.open(project) as store:
        assert store.warnings == [] and store.version == 11


def test_a_repeated_line_followed_by_more_and_a_gap_are_damage_naming_the_line(tmp_path):
    project = tmp_path / "p"
    _project(project, 4)
    (project / "labels.json").unlink()
    lines = _lines(project)
    journal = project / "journal.jsonl"
    journal.write_bytes(lines[0] + lines[1] + lines[1] + lines[2])
    with pytest.raises(DataError, match=r"line 3: repeats line 2 \(edit 2\) byte for byte, and more lines follow"):
        LabelStore.open(project)
    journal.write_bytes(lines[0] + lines[2])
    with pytest.raises(DataError, match=r"line 2: edit number 3 where 2 was expected"):
        LabelStore.open(project)


def test_a_journal_replaced_by_an_older_copy_opens_read_only(tmp_path):
    project = tmp_path / "p"
    _project(project, 20, snapshot_every=10)
    lines = _lines(project)
    (project / "journal.jsonl").write_bytes(b"".join(lines[:15]))  # intact lines, but fewer than the snapshot's
    with LabelStore.open(project) as store:
        assert "ends at byte" in store.read_only and "records edits up to 20" in store.read_only
        assert store.version == 20


def test_damage_found_by_a_writer_that_is_already_open_is_an_error_naming_the_line(tmp_path):
    project = tmp_path / "p"
    _project(project, 3)
    store = LabelStore.open(project)
    journal = project / "journal.jsonl"
    journal.write_bytes(journal.read_bytes() + b'{"crc":"00000000","op":{},"seq":4}\n')
    with pytest.raises(DataError, match="line 4: damaged entry"):
        _add(store, "o3")
    with pytest.raises(DataError, match="line 4: damaged entry"):
        store.close()  # no snapshot over the damage; the files are released all the same
    assert store._lock_fd is None
    with LabelStore.open(project) as reopened:  # the snapshot of edit 3 stands in
        assert "line 4: damaged entry" in reopened.read_only and reopened.version == 3


def test_the_whole_file_check_reads_canonical_lines_without_parsing_and_others_by_parsing(tmp_path):
    from annotate.journal import _verified_seq

    line = encode_entry(7, {"op": "set_frame", "frame": "f", "value": {"status": "ok", "flags": []}})[:-1]
    assert _verified_seq(line) == 7
    assert _verified_seq(json.dumps(json.loads(line), indent=1).replace("\n", "").encode()) == 7  # not canonical
    assert _verified_seq(line.replace(b'"ok"', b'"no"')) is None
    assert _verified_seq(b"") is None and _verified_seq(b"\0" * 10) is None
    path = tmp_path / "j.jsonl"
    path.write_bytes(b"".join(encode_entry(i, {"op": "undo"}) for i in range(1, 4)))
    tail = Journal(path).read(offset=0, last_seq=0, whole=True)
    assert [s for s, _ in tail.entries] == [1, 2, 3] and tail.damage is None and tail.end_line == 4


# -- the command ---------------------------------------------------------------------------------------

def test_the_command_rebuilds_a_journal_and_refuses_without_a_project(tmp_path, capsys):
    project = tmp_path / "p"
    _project(project, 3)
    (project / "journal.jsonl").unlink()
    assert main(["annotate", str(tmp_path / "seq"), "--rebuild-journal"]) == 2
    assert "--rebuild-journal needs --project" in capsys.readouterr().err
    assert main(["annotate", str(tmp_path / "seq"), "--project", str(project), "--rebuild-journal"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rebuilt from the labels up to edit 3" in err[0]
    assert main(["annotate", str(tmp_path / "seq"), "--project", str(project), "--rebuild-journal"]) == 2
    assert "the journal is intact" in capsys.readouterr().err


@pytest.mark.slow
def test_the_command_warns_of_a_cut_off_line_and_a_read_only_project(tmp_path, tiny_sequence, capsys):
    folder = tiny_sequence / "real" / "test" / "scene_1"
    project = tmp_path / "project"
    with LabelStore.open(project, sequence=folder.resolve()) as store:
        _add(store, "o0")
    journal = project / "journal.jsonl"
    journal.write_bytes(journal.read_bytes() + encode_entry(2, {"op": "undo"})[:20])
    assert main(["annotate", str(folder), "--project", str(project)]) == 0
    err = capsys.readouterr().err
    assert "warning: " + str(journal) + ": line 2: the last line is incomplete (20 bytes" in err
    journal.unlink()
    assert main(["annotate", str(folder), "--project", str(project)]) == 0  # the labels can still be seen
    captured = capsys.readouterr()
    assert len(json.loads(captured.out)["objects"]) == 1
    [warning] = [line for line in captured.err.splitlines() if line.startswith("warning:")]
    assert "open read-only" in warning
    command = shlex.split(warning.rpartition(": ")[2])
    assert command[0] == "nocs-studio" and main(command[1:]) == 0
    assert main(["annotate", str(folder), "--project", str(project)]) == 0
    assert "warning" not in capsys.readouterr().err


# -- killed writers whose batches fail halfway ---------------------------------------------------------

FAILING_WRITER = r"""
import sys
import numpy as np
import annotate.operations as operations
from annotate import LabelEditError, LabelStore

project, name, count, snapshot_every = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
real = operations.normalise_frame_state
def boom(value):  # an unexpected exception inside a batch, not a refused edit
    if value.get("flags") == ["boom"]:
        raise RuntimeError("injected")
    return real(value)
operations.normalise_frame_state = boom
store = LabelStore.open(project, snapshot_every=snapshot_every)

def bump(state):
    x = state["objects"]["obj-1"]["translation"][0]
    return {"op": "update_object", "id": "obj-1", "fields": {"translation": [x + 1.0, 0.0, 0.0]}}

for i in range(count):
    object_id = store.add_object(class_id=1 + i % 6, world_pose=np.eye(4), size_m=[0.1, 0.2, 0.3],
                                 instance_name=f"{name}-{i}")
    bad = {"flags": 5} if i % 2 else {"flags": ["boom"]}
    try:  # first a valid op (reject the new object, bump the counter), then one that fails
        store.apply({"op": "batch", "ops": [
            {"op": "update_object", "id": object_id, "fields": {"status": "rejected"}},
            {"op": "update_object", "id": "obj-1", "fields": {"translation": [-1e6, 0.0, 0.0]}},
            {"op": "set_frame", "frame": f"f{i}", "value": bad}]})
        raise SystemExit("the failing batch was accepted")
    except (LabelEditError, RuntimeError):
        pass
    seq = store.apply(bump)
    print(f"ack {i} {object_id} {seq}", flush=True)
store.close()
"""


def _kill_trial(tmp_path: Path, trial: int, rng: random.Random) -> tuple[int, int, bool]:
    """One writer killed after a random number of acknowledgements; checks the project.

    Returns:
        ``(edits in the journal, acknowledged pairs, whether the kill cut a line short)``.
    """
    project = tmp_path / f"p{trial}"
    with LabelStore.open(project) as store:
        store.add_object(class_id=4, world_pose=np.eye(4), size_m=[1, 1, 1], instance_name="counter")
    script = tmp_path / "failing_writer.py"
    script.write_text(FAILING_WRITER)
    repo = str(Path(annotate.__file__).resolve().parent.parent)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([repo, os.environ.get("PYTHONPATH", "")])}
    kill_after = rng.randint(1, 40)
    writer = subprocess.Popen([sys.executable, str(script), str(project), "k", "400", str(rng.choice((3, 7, 50)))],
                              stdout=subprocess.PIPE, text=True, env=env)
    acked = []
    for line in writer.stdout:
        if line.startswith("ack"):
            acked.append(line.split())
            if len(acked) == kill_after:
                writer.send_signal(signal.SIGKILL)
                break
    rest, _ = writer.communicate(timeout=60)
    acked += [line.split() for line in rest.splitlines() if line.startswith("ack")]
    assert writer.returncode == -signal.SIGKILL, f"trial {trial}: the writer ended with {writer.returncode}"

    with LabelStore.open(project) as store:
        assert store.read_only is None and all("incomplete" in w for w in store.warnings)
        objects = store.labels.objects
        for _, i, object_id, _ in acked:  # every acknowledged edit is there
            assert objects[object_id].instance_name == f"k-{i}"
        made = len(objects) - 1
        assert made >= len(acked)
        assert objects["obj-1"].world_pose[0, 3] in (made, made - 1)  # no failed batch's counter change
        assert all(o.status == "draft" for o in objects.values())  # no failed batch's first op
        loaded, torn = store.state, store.torn_bytes > 0
    assert _replayed(project) == loaded, f"trial {trial}: the journal does not replay to the loaded labels"
    return store.version, len(acked), torn


@pytest.mark.slow
def test_sigkill_with_batches_failing_halfway_keeps_every_acknowledged_edit(tmp_path):
    """A few trials here; ``NOCS_KILL_TRIALS=50`` runs the full measurement."""
    trials = int(os.environ.get("NOCS_KILL_TRIALS", "3"))
    rng = random.Random(15)
    results = [_kill_trial(tmp_path, trial, rng) for trial in range(trials)]
    edits, acked = [r[0] for r in results], [r[1] for r in results]
    print(f"{trials} SIGKILL trials passed: {sum(acked)} acknowledged add+bump pairs all present, "
          f"edits per journal {min(edits)}..{max(edits)}, {sum(r[2] for r in results)} kills cut a line short")
