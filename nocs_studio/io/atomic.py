"""Atomic file writes: a failed or killed run never leaves a half-written file over a good one."""

from __future__ import annotations

import contextlib
import ctypes
import os
import tempfile
from collections.abc import Iterator
from contextvars import ContextVar
from pathlib import Path

_DEFERRED: ContextVar[set[Path] | None] = ContextVar("deferred_sync", default=None)


@contextlib.contextmanager
def deferred_sync() -> Iterator[None]:
    """Atomic writes inside the block rename without an fsync each; one sync makes them durable at its end.

    A killed process still never leaves a half-written file under a final name (the rename is
    atomic either way); what is deferred is durability against a power cut, which the block's
    end provides with one filesystem sync instead of two fsyncs per file (~4 ms each). Write
    the file that marks a batch complete after the block, so it is durable only after its data.
    """
    folders: set[Path] = set()
    token = _DEFERRED.set(folders)
    try:
        yield
    finally:
        _DEFERRED.reset(token)
    _sync_filesystems(folders)


def _sync_filesystems(folders: set[Path]) -> None:
    """Flush the filesystems holding ``folders`` (Linux ``syncfs``, once per device; else ``os.sync``)."""
    syncfs = getattr(ctypes.CDLL(None, use_errno=True), "syncfs", None) if os.name == "posix" else None
    devices: set[int] = set()
    for folder in folders:
        fd = os.open(folder, os.O_RDONLY)
        try:
            device = os.fstat(fd).st_dev
            if device in devices:
                continue
            devices.add(device)
            if syncfs is None or syncfs(fd) != 0:
                os.sync()
        finally:
            os.close(fd)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temp file in the same folder, fsync and rename.

    Inside ``deferred_sync`` the fsyncs wait for the end of the block.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    deferred = _DEFERRED.get()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes the file private (0600); keep the mode of the file replaced, else 0644.
        os.fchmod(fd, path.stat().st_mode & 0o777 if path.exists() else 0o644)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            if deferred is None:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if deferred is not None:
        deferred.add(path.parent)
        return
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))
