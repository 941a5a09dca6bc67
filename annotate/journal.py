"""The append-only edit journal: one JSON line per edit, with a sequence number and a checksum.

A line is ``{"seq": N, "op": {...}, "crc": "xxxxxxxx"}`` where ``crc`` is the CRC-32 of the canonical
JSON of ``[seq, op]``. Sequence numbers start at 1 and increase by one, so a reader can tell a
complete journal from a damaged one. A process killed while appending leaves at most one torn last
line (no newline, or a bad checksum): readers drop it and the next writer truncates it away before
appending, so it never affects the edits before it. A bad line anywhere else is real damage and is
reported, never skipped silently.

The journal itself does no locking: callers hold the project lock (``annotate.store``) while they
read the tail and append.
"""

from __future__ import annotations

import json
import os
import zlib
from dataclasses import dataclass
from pathlib import Path

from nocs_studio.errors import DataError


def canonical_json(value) -> str:
    """Deterministic compact JSON (sorted keys), the form that checksums are computed over."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _checksum(seq: int, op: dict) -> str:
    return f"{zlib.crc32(canonical_json([seq, op]).encode('utf-8')):08x}"


def encode_entry(seq: int, op: dict) -> bytes:
    """One journal line (with its newline) for edit number ``seq``."""
    return (canonical_json({"seq": seq, "op": op, "crc": _checksum(seq, op)}) + "\n").encode("utf-8")


def _decode_line(line: bytes) -> tuple[int, dict] | None:
    """``(seq, op)`` of a complete line, or None when it is not a valid entry."""
    try:
        entry = json.loads(line.decode("utf-8"))
        seq, op, crc = entry["seq"], entry["op"], entry["crc"]
    except (UnicodeDecodeError, json.JSONDecodeError, TypeError, KeyError):
        return None
    if not isinstance(seq, int) or not isinstance(op, dict) or crc != _checksum(seq, op):
        return None
    return seq, op


@dataclass(frozen=True)
class JournalTail:
    """What a read of the journal from some offset found.

    Attributes:
        entries: ``(seq, op)`` of the valid entries, in order.
        end_offset: the byte offset just after the last valid entry (where the next append goes).
        torn_bytes: bytes after ``end_offset`` that belong to a torn (killed mid-write) last line.
    """

    entries: list[tuple[int, dict]]
    end_offset: int
    torn_bytes: int


class Journal:
    """An append-only journal file.

    Args:
        path: the journal file (created on the first append).
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def read(self, *, offset: int = 0, last_seq: int = 0) -> JournalTail:
        """Read the entries after byte ``offset``, which must follow edit number ``last_seq``.

        Raises:
            DataError: a damaged line that is not the last one, or a gap in the sequence numbers.
        """
        if not self.path.exists():
            if offset:
                raise DataError(self.path, f"the journal is missing but edits up to {last_seq} were read from it")
            return JournalTail([], 0, 0)
        with open(self.path, "rb") as f:
            f.seek(offset)
            data = f.read()
        entries: list[tuple[int, dict]] = []
        position = 0
        expected = last_seq + 1
        while position < len(data):
            newline = data.find(b"\n", position)
            if newline < 0:  # no newline: the last line was cut short by a kill
                break
            decoded = _decode_line(data[position:newline])
            if decoded is None:
                if data[newline + 1:].strip(b"\0\n"):
                    line_number = self._line_number(offset + position)
                    raise DataError(self.path, "damaged entry (bad checksum or JSON) followed by more entries",
                                    field=f"line {line_number}")
                break  # a damaged last line: torn write
            seq, op = decoded
            if seq != expected:
                raise DataError(self.path, f"edit number {seq} where {expected} was expected (entries lost or "
                                "duplicated)", field=f"line {self._line_number(offset + position)}")
            entries.append((seq, op))
            expected += 1
            position = newline + 1
        return JournalTail(entries, offset + position, len(data) - position)

    def _line_number(self, byte_offset: int) -> int:
        with open(self.path, "rb") as f:
            return f.read(byte_offset).count(b"\n") + 1

    def append(self, seq: int, op: dict, *, at_offset: int) -> int:
        """Append edit ``seq`` at byte ``at_offset`` (dropping a torn tail there), flush and fsync.

        Returns:
            The offset just after the new entry. When this returns, the edit is on disk.
        """
        line = encode_entry(seq, op)
        new_file = not self.path.exists()
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT, 0o644)
        try:
            if os.fstat(fd).st_size != at_offset:
                os.ftruncate(fd, at_offset)
            os.lseek(fd, at_offset, os.SEEK_SET)
            view = memoryview(line)
            while view:
                written = os.write(fd, view)
                view = view[written:]
            os.fsync(fd)
        finally:
            os.close(fd)
        if new_file:  # make the file's directory entry durable too
            dir_fd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dir_fd)
            finally:
                os.close(dir_fd)
        return at_offset + len(line)
