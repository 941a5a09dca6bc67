"""Restricted unpickling of untrusted files, and pickles that numpy 1.x can read."""

from __future__ import annotations

import io
import os
import pickle
import pickletools
import struct
from collections import OrderedDict

import numpy as np
import pytest

from nocs_studio.errors import DataError
from nocs_studio.io.portable_pickle import _PortablePickler, portable_pickle_bytes
from nocs_studio.io.safe_pickle import safe_load_pickle, safe_loads


class _RunsShell:
    """Unpickling this with plain pickle would run a shell command."""

    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return (os.system, (self.command,))


class _Evaluates:
    def __init__(self, source: str):
        self.source = source

    def __reduce__(self):
        return (eval, (self.source,))


class _Py2Pickler(_PortablePickler):
    """Writes ``bytes`` as Python 2 ``str`` opcodes, as Python 2 era pickles of arrays have them."""

    dispatch = dict(_PortablePickler.dispatch)

    def _save_py2_str(self, obj: bytes) -> None:
        if len(obj) < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([len(obj)]) + obj)
        else:
            self.write(pickle.BINSTRING + struct.pack("<i", len(obj)) + obj)
        self.memoize(obj)

    dispatch[bytes] = _save_py2_str


def _globals(data: bytes) -> list[str]:
    names = []
    ops = list(pickletools.genops(data))
    for i, (op, arg, _) in enumerate(ops):
        if op.name == "GLOBAL":
            names.append(arg.replace(" ", "."))
        elif op.name == "STACK_GLOBAL":
            names.append(f"{ops[i - 2][1]}.{ops[i - 1][1]}")
    return names


def _sample() -> dict:
    return {
        "image_path": "data/camera/val/00000/0000",
        "image_id": 3,
        "gt_RTs": np.eye(4)[None].repeat(2, axis=0),
        "gt_class_ids": np.array([1, 6], dtype=np.int32),
        "empty": np.zeros((0, 4, 4)),
        "scalar": np.float32(0.25),
        "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3)),
        "nested": [(1, 2.5, None, True), {"k": b"\x00\xff"}, {3, 4}, OrderedDict(a=1)],
    }


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype
            np.testing.assert_array_equal(a[key], b[key])
        else:
            assert a[key] == b[key]


@pytest.mark.parametrize("protocol", [0, 2, 3, 4, 5])
def test_plain_data_loads_for_every_protocol(tmp_path, protocol):
    path = tmp_path / "ok.pkl"
    path.write_bytes(pickle.dumps(_sample(), protocol=protocol))
    _assert_same(safe_load_pickle(path), _sample())


def test_malicious_pickle_is_refused_without_running(tmp_path):
    marker = tmp_path / "pwned"
    for payload in (
        _RunsShell(f"touch {marker}"),
        _Evaluates(f"open({str(marker)!r}, 'w').write('x')"),
        {"gt_RTs": np.eye(4), "x": [_RunsShell(f"touch {marker}")]},  # hidden inside plain data
    ):
        path = tmp_path / "evil.pkl"
        path.write_bytes(pickle.dumps(payload, protocol=2))
        with pytest.raises(DataError) as info:
            safe_load_pickle(path)
        message = str(info.value)
        assert str(path) in message
        assert "forbidden global" in message
        assert ("posix.system" in message or "os.system" in message) or "builtins.eval" in message
        assert not marker.exists()


@pytest.mark.parametrize(
    "name", ["builtins.getattr", "subprocess.Popen", "numpy.load", "copyreg._reconstructor", "builtins.bytes"]
)
def test_other_globals_are_refused(name):
    module, attr = name.rsplit(".", 1)
    data = b"\x80\x02c" + f"{module}\n{attr}\n".encode() + b")R."
    if name == "builtins.bytes":  # allowed, but not bytes(n), which would allocate n bytes
        data = b"\x80\x02cbuiltins\nbytes\nJ\x00\x00\x00\x10\x85R."
        with pytest.raises(DataError, match="corrupt"):
            safe_loads(data, source="x.pkl")
        return
    with pytest.raises(DataError, match=f"forbidden global {name}"):
        safe_loads(data, source="x.pkl")


def test_truncated_and_garbage_pickles(tmp_path):
    good = pickle.dumps(_sample(), protocol=4)
    for name, data in (("truncated", good[: len(good) // 2]), ("garbage", b"\x00\x01not a pickle"), ("empty", b"")):
        path = tmp_path / f"{name}.pkl"
        path.write_bytes(data)
        with pytest.raises(DataError, match="corrupt or truncated pickle") as info:
            safe_load_pickle(path)
        assert str(path) in str(info.value)
    with pytest.raises(DataError, match="file not found"):
        safe_load_pickle(tmp_path / "missing.pkl")


def test_python2_era_pickle_falls_back_to_latin1():
    buffer = io.BytesIO()
    values = np.array([1.5, -2.25, 1e300])  # 1e300's bytes are not ASCII
    _Py2Pickler(buffer, protocol=2).dump({"a": values, "path": b"data/real/test/scene_1/0000"})
    data = buffer.getvalue()
    with pytest.raises(UnicodeDecodeError):
        pickle.loads(data)  # what plain pickle does with it
    loaded = safe_loads(data)
    np.testing.assert_array_equal(loaded["a"], values)
    assert loaded["path"] == "data/real/test/scene_1/0000"


def test_portable_pickles_name_numpy_core_not_numpy_private_core():
    data = portable_pickle_bytes(_sample())
    names = _globals(data)
    assert "numpy.core.multiarray._reconstruct" in names
    assert "numpy.core.multiarray.scalar" in names
    assert not any(n.startswith("numpy._core") for n in names)
    _assert_same(pickle.loads(data), _sample())
    _assert_same(safe_loads(data), _sample())
