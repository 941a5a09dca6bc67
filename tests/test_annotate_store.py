"""The label store: journaled edits survive kills, concurrent writers, damaged files and restarts."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import annotate
from annotate import LabelEditError, LabelStore
from annotate.journal import encode_entry
from nocs_studio.errors import DataError
from nocs_studio.geometry import make_transform, rotation_about_y

WRITER_SCRIPT = r"""
import sys, time
from pathlib import Path
import numpy as np
from annotate import LabelStore

project, name, count, snapshot_every = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
go = Path(project) / "go"
store = LabelStore.open(project, snapshot_every=snapshot_every)
print("ready", flush=True)
while not go.exists():
    time.sleep(0.005)

def bump_counter(state):
    # read-modify-write of a shared value: only correct if every writer sees the others' edits first
    x = state["objects"]["obj-1"]["translation"][0]
    return {"op": "update_object", "id": "obj-1", "fields": {"translation": [x + 1.0, 0.0, 0.0]}}

for i in range(count):
    pose = np.eye(4)
    pose[:3, 3] = [i * 0.01, 0.0, 0.0]
    object_id = store.add_object(class_id=1 + i % 6, world_pose=pose, size_m=[0.1, 0.2, 0.3],
                                 instance_name=f"{name}-{i}")
    seq = store.apply(bump_counter)
    print(f"ack {i} {object_id} {seq}", flush=True)
store.refresh()
print(f"seen {len(store.labels.objects)}", flush=True)
store.close()
"""


def _pose(yaw: float, t: tuple[float, float, float]) -> np.ndarray:
    return make_transform(rotation_about_y(yaw), np.array(t))


def _writer(tmp_path: Path, project: Path, name: str, count: int, snapshot_every: int) -> subprocess.Popen:
    script = tmp_path / "writer.py"
    script.write_text(WRITER_SCRIPT)
    # the writer imports annotate from this checkout, however the package is installed
    repo = str(Path(annotate.__file__).resolve().parent.parent)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([repo, os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, str(script), str(project), name, str(count), str(snapshot_every)],
                            stdout=subprocess.PIPE, text=True, env=env)


def _new_project_with_counter(project: Path) -> None:
    with LabelStore.open(project) as store:
        store.add_object(class_id=4, world_pose=np.eye(4), size_m=[1, 1, 1], instance_name="counter")


def _journal_seqs(project: Path) -> list[int]:
    return [json.loads(line)["seq"] for line in (project / "journal.jsonl").read_text().splitlines()]


def test_edits_undo_redo_survive_restart(tmp_path):
    with LabelStore.open(tmp_path / "p", snapshot_every=3) as store:
        mug = store.add_object(class_id=6, world_pose=_pose(0.3, (0.1, 0.0, 0.5)), size_m=[0.12, 0.1, 0.09],
                               instance_name="mug_white")
        can = store.add_object(class_id=4, world_pose=np.eye(4), size_m=[0.07, 0.12, 0.07])
        store.update_object(mug, world_pose=_pose(0.5, (0.2, 0.0, 0.5)), status="refined")
        store.set_object_frame(mug, "scene_1/0003", world_pose=_pose(0.6, (0.2, 0.01, 0.5)), flags=("occluded",),
                               status="bad")
        store.set_frame_status("scene_1/0003", status="bad", flags=("blur",))
        store.remove_object(can)
        store.undo()  # the can is back
        store.undo()  # the frame status is gone
        assert set(store.labels.objects) == {mug, can} and "scene_1/0003" not in store.labels.frames
    with LabelStore.open(tmp_path / "p") as store:
        labels = store.labels
        assert set(labels.objects) == {mug, can}
        label = labels.objects[mug]
        np.testing.assert_allclose(label.world_pose, _pose(0.5, (0.2, 0.0, 0.5)))
        np.testing.assert_allclose(label.pose_in_frame("scene_1/0003"), _pose(0.6, (0.2, 0.01, 0.5)))
        np.testing.assert_allclose(label.pose_in_frame("scene_1/0000"), label.world_pose)
        assert label.frames["scene_1/0003"].flags == ("occluded",) and label.status == "refined"
        store.redo()  # redo history survived the restart: the frame status comes back
        assert store.labels.frames["scene_1/0003"] == {"status": "bad", "flags": ("blur",)}
        store.undo()
        store.undo()  # the override goes
        store.undo()  # the update goes
        np.testing.assert_allclose(store.labels.objects[mug].world_pose, _pose(0.3, (0.1, 0.0, 0.5)))
        assert store.labels.objects[mug].frames == {}
        store.undo()
        store.undo()
        assert store.labels.objects == {} and not store.can_undo
        with pytest.raises(LabelEditError, match="nothing to undo"):
            store.undo()


def test_rejected_edits_write_nothing(tmp_path):
    with LabelStore.open(tmp_path / "p") as store:
        oid = store.add_object(class_id=2, world_pose=np.eye(4), size_m=[0.2, 0.1, 0.2])
        size = (tmp_path / "p" / "journal.jsonl").stat().st_size
        bad_rotation = np.eye(4)
        bad_rotation[0, 0] = 2.0
        for edit in (
            lambda: store.update_object("obj-99", status="reviewed"),
            lambda: store.update_object(oid, size_m=[0.1, -0.1, 0.1]),
            lambda: store.update_object(oid, world_pose=bad_rotation),
            lambda: store.update_object(oid, class_id=7),
            lambda: store.apply({"op": "batch", "ops": [{"op": "remove_object", "id": oid},
                                                        {"op": "remove_object", "id": oid}]}),
            lambda: store.redo(),
        ):
            with pytest.raises(LabelEditError):
                edit()
        assert (tmp_path / "p" / "journal.jsonl").stat().st_size == size
        assert list(store.labels.objects) == [oid] and store.version == 1


def test_batch_undoes_as_one_step_and_remove_undo_restores_frames(tmp_path):
    with LabelStore.open(tmp_path / "p") as store:
        oid = store.add_object(class_id=5, world_pose=np.eye(4), size_m=[0.3, 0.02, 0.2])
        store.set_object_frame(oid, "f1", flags=("truncated",))
        store.apply({"op": "batch", "ops": [
            {"op": "update_object", "id": oid, "fields": {"status": "reviewed"}},
            {"op": "set_frame", "frame": "f1", "value": {"status": "ok"}},
        ]})
        store.undo()
        assert store.labels.objects[oid].status == "draft" and store.labels.frames == {}
        store.remove_object(oid)
        store.undo()
        assert store.labels.objects[oid].frames["f1"].flags == ("truncated",)


def test_sigkill_mid_burst_keeps_every_acknowledged_edit(tmp_path):
    project = tmp_path / "p"
    _new_project_with_counter(project)
    (project / "go").touch()
    writer = _writer(tmp_path, project, "k", 400, 7)
    acked = []
    for line in writer.stdout:
        if line.startswith("ack"):
            acked.append(line.split())
            if len(acked) == 25:
                writer.send_signal(signal.SIGKILL)
                break
    rest, _ = writer.communicate(timeout=30)  # acknowledgements already printed before the kill count too
    acked += [line.split() for line in rest.splitlines() if line.startswith("ack")]
    assert writer.returncode == -signal.SIGKILL and 25 <= len(acked) < 400

    with LabelStore.open(project) as store:
        objects = store.labels.objects
        for _, i, object_id, _ in acked:
            assert objects[object_id].instance_name == f"k-{i}"
        made = len(objects) - 1
        assert made >= len(acked)
        counter = objects["obj-1"].world_pose[0, 3]
        assert counter in (made, made - 1)  # the kill may fall between an add and its counter bump
        # the undo history is intact: every edit undoes in reverse order, back to the empty project
        def counts(labels):
            return len(labels.objects), labels.objects["obj-1"].world_pose[0, 3]

        while counts(store.labels) != (1, 0):
            (objects_before, counter_before) = counts(store.labels)
            store.undo()
            (objects_after, counter_after) = counts(store.labels)
            # each undo takes back exactly one edit: an add or a counter bump
            assert (objects_before - objects_after, counter_before - counter_after) in ((1, 0), (0, 1))
        assert store.labels.objects["obj-1"].instance_name == "counter"


def test_two_concurrent_writers_lose_and_interleave_nothing(tmp_path):
    project = tmp_path / "p"
    _new_project_with_counter(project)
    count = 30
    writers = [_writer(tmp_path, project, name, count, 4) for name in ("a", "b")]
    for writer in writers:
        assert writer.stdout.readline().strip() == "ready"
    (project / "go").touch()
    outputs = [writer.communicate(timeout=60)[0] for writer in writers]
    assert [writer.returncode for writer in writers] == [0, 0]

    seqs = _journal_seqs(project)
    assert seqs == list(range(1, 2 + 4 * count))  # every line intact, numbered without gaps
    assert max(int(out.split("seen ")[1]) for out in outputs) == 2 * count + 1
    with LabelStore.open(project) as store:
        objects = store.labels.objects
        names = sorted(o.instance_name for o in objects.values())
        assert names == sorted(["counter"] + [f"{n}-{i}" for n in "ab" for i in range(count)])
        # no lost update: each writer read the other's latest counter before bumping it
        assert objects["obj-1"].world_pose[0, 3] == 2 * count
        for out, name in zip(outputs, "ab"):
            acks = [line.split() for line in out.splitlines() if line.startswith("ack")]
            assert [objects[a[2]].instance_name for a in acks] == [f"{name}-{i}" for i in range(count)]
            assert [int(a[3]) for a in acks] == sorted(int(a[3]) for a in acks)
        from_snapshot = store.state
    (project / "labels.json").unlink()
    with LabelStore.open(project) as store:  # a full replay of the journal agrees with the snapshot
        assert store.state == from_snapshot


def test_writers_in_one_process_see_each_other(tmp_path):
    first = LabelStore.open(tmp_path / "p")
    second = LabelStore.open(tmp_path / "p")
    seen = []
    second.subscribe(lambda seq, op, local: seen.append((seq, op["op"], local)))
    oid = first.add_object(class_id=3, world_pose=np.eye(4), size_m=[0.1, 0.08, 0.06])
    assert second.has_news() and second.refresh() == 1 and not second.has_news()
    assert seen == [(1, "add_object", False)] and oid in second.labels.objects
    second.update_object(oid, status="reviewed")  # applies on top of the first writer's edit
    assert seen[-1] == (2, "update_object", True)
    first.undo()  # undo is shared: it undoes the latest edit, the second writer's
    second.refresh()
    assert second.labels.objects[oid].status == "draft" and second.version == first.version == 3
    first.close()
    second.close()


def test_corrupt_snapshot_is_rebuilt_from_the_journal(tmp_path):
    project = tmp_path / "p"
    with LabelStore.open(project, snapshot_every=2) as store:
        for i in range(5):
            store.add_object(class_id=1, world_pose=_pose(i, (i, 0, 0)), size_m=[0.1, 0.3, 0.1])
        store.undo()
        expected = store.state
    snapshot = project / "labels.json"
    snapshot.write_text(snapshot.read_text()[:100])  # truncated JSON
    with LabelStore.open(project) as store:
        assert "unreadable" in store.recovered and store.state == expected
        assert store.can_redo
    data = json.loads(snapshot.read_text())
    data["labels"]["objects"]["obj-1"]["class_id"] = 2  # valid JSON, content changed
    snapshot.write_text(json.dumps(data))
    with LabelStore.open(project) as store:
        assert "checksum" in store.recovered and store.state == expected
    with LabelStore.open(project) as store:
        assert store.recovered is None  # the rebuilt snapshot was written back


def test_corrupt_snapshot_without_journal_is_a_clear_error(tmp_path):
    project = tmp_path / "p"
    with LabelStore.open(project) as store:
        store.add_object(class_id=1, world_pose=np.eye(4), size_m=[0.1, 0.3, 0.1])
    (project / "journal.jsonl").unlink()
    (project / "labels.json").write_text("garbage")
    with pytest.raises(DataError, match="labels.json: the snapshot is unreadable"):
        LabelStore.open(project)


def test_torn_journal_tail_is_dropped_and_overwritten(tmp_path):
    project = tmp_path / "p"
    with LabelStore.open(project, snapshot_every=100) as store:
        for i in range(3):
            store.add_object(class_id=2, world_pose=np.eye(4), size_m=[0.2, 0.1, 0.2], instance_name=f"b{i}")
        expected = store.state
    (project / "labels.json").unlink()  # force a replay of the whole journal
    journal = project / "journal.jsonl"
    good = journal.read_bytes()
    torn = encode_entry(4, {"op": "remove_object", "id": "obj-1"})
    for tail in (torn[: len(torn) // 2], b"\0" * 40):  # cut short by a kill, zeros left by a machine crash
        journal.write_bytes(good + tail)
        store = LabelStore.open(project)
        assert store.torn_bytes == len(tail) and store.state == expected
        assert store.warnings == [store.warnings[0]] and f"line 4: the last line is incomplete ({len(tail)} bytes" in \
            store.warnings[0] and "edits up to 3" in store.warnings[0]
        store.update_object("obj-2", instance_name="renamed")  # the next edit replaces the torn line
        store.close()
        (project / "labels.json").unlink()
        with LabelStore.open(project) as reopened:
            assert reopened.torn_bytes == 0 and reopened.labels.objects["obj-2"].instance_name == "renamed"
            assert _journal_seqs(project) == [1, 2, 3, 4]
        journal.write_bytes(good)
        (project / "labels.json").unlink()
    # a complete last line with a bad checksum was written whole (the newline comes last): damage, not a torn write
    journal.write_bytes(good + torn[:-3] + b"}}\n")
    with pytest.raises(DataError, match=r"journal.jsonl: line 4: damaged entry"):
        LabelStore.open(project)


def test_damage_before_the_last_journal_line_is_reported(tmp_path):
    project = tmp_path / "p"
    with LabelStore.open(project) as store:
        for _ in range(3):
            store.add_object(class_id=2, world_pose=np.eye(4), size_m=[0.2, 0.1, 0.2])
    (project / "labels.json").unlink()
    journal = project / "journal.jsonl"
    lines = journal.read_bytes().splitlines(keepends=True)
    journal.write_bytes(lines[0] + lines[1].replace(b'"class_id":2', b'"class_id":3') + lines[2])
    with pytest.raises(DataError, match=r"journal.jsonl: line 2: damaged entry"):
        LabelStore.open(project)
    journal.write_bytes(lines[0] + lines[2])
    with pytest.raises(DataError, match=r"line 2: edit number 3 where 2 was expected"):
        LabelStore.open(project)


def test_missing_project_is_a_clear_error(tmp_path):
    with pytest.raises(DataError, match="not an annotation project"):
        LabelStore.open(tmp_path / "nothing", create=False)


def test_history_forgets_beyond_its_limit_and_bad_numbers_are_refused(tmp_path):
    from annotate.operations import History
    from annotate.labels import empty_state

    state, history = empty_state(), History(limit=2)
    for i in range(3):
        history.apply(state, {"op": "set_frame", "frame": f"f{i}", "value": {"status": "ok"}})
    history.apply(state, {"op": "undo"})
    history.apply(state, {"op": "undo"})
    assert list(state["frames"]) == ["f0"]
    with pytest.raises(LabelEditError, match="nothing to undo"):
        history.apply(state, {"op": "undo"})
    with LabelStore.open(tmp_path / "p") as store:
        with pytest.raises(LabelEditError, match="not valid JSON data"):
            store.add_object(class_id=1, world_pose=np.eye(4), size_m=[0.1, float("nan"), 0.1])
        assert store.version == 0


def test_threads_of_one_server_serialise_their_edits(tmp_path):
    """Two browser tabs through one server: threads sharing a store, and a second store, in one process."""
    import threading

    project = tmp_path / "p"
    _new_project_with_counter(project)
    shared = LabelStore.open(project)
    other = LabelStore.open(project)

    def bump(state):
        x = state["objects"]["obj-1"]["translation"][0]
        return {"op": "update_object", "id": "obj-1", "fields": {"translation": [x + 1.0, 0.0, 0.0]}}

    def worker(store):
        for _ in range(40):
            store.apply(bump)

    threads = [threading.Thread(target=worker, args=(store,)) for store in (shared, shared, other)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    shared.refresh()
    assert shared.labels.objects["obj-1"].world_pose[0, 3] == 120
    assert _journal_seqs(project) == list(range(1, 122))
    shared.close()
    other.close()
