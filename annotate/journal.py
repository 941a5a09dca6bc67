"""The append-only edit journal: one JSON line per edit, with a sequence number and a checksum.

A line is ``{"seq": N, "op": {...}, "crc": "xxxxxxxx"}`` where ``crc`` is the CRC-32 of the canonical
JSON of ``[seq, op]``. Sequence numbers start at 1 and increase by one, so a reader can tell a
complete journal from a damaged one. A journal rebuilt from a snapshot (``annotate.store``) starts
instead with one ``restore`` entry numbered N that carries the whole label state after edit N.

What a reader accepts, and why:

- an incomplete last line (no final newline) is a *torn write*: a process killed (or a machine that
  crashed) while appending leaves at most that one line, whose edit was never acknowledged (the
  append returns only after its fsync). Readers skip it and report its size; the next append
  overwrites it.
- a last line that repeats the line before it byte for byte (same number, edit and checksum) is the
  same edit written twice (a copy or sync tool re-appending the last record): it is applied once and
  reported; the next append overwrites the copy, which holds nothing the line before does not.
- anything else that does not check out is damage: a complete line with a bad checksum or JSON (an
  append writes its newline last, so a complete line was written whole), a gap or repeat in the
  numbering, a file shorter than the snapshot says. It is reported as ``JournalDamage`` naming the
  line, never skipped, and nothing is truncated or deleted.

Opening a project checks every line of the file, also those before the snapshot's offset, so damage
is found while the snapshot can still stand in for the journal. Two things keep that fast for long
journals: the snapshot records the CRC-32 of the journal's bytes before its offset as its writer had
checked them, so an unchanged prefix costs one pass over its bytes (about a millisecond per 1.5 MB);
otherwise each line's checksum is compared without parsing its JSON (a line written here is
canonical JSON, so the edit's canonical text is a slice of the line). Only the lines after the
snapshot are parsed.

The journal itself does no locking: callers hold the project lock (``annotate.store``) while they
read the tail and append.
"""

from __future__ import annotations

import json
import os
import re
import zlib
from dataclasses import dataclass
from pathlib import Path

from nocs_studio.errors import DataError
from nocs_studio.io.atomic import atomic_write_bytes

RESTORE_OP = "restore"
"""The operation of a rebuilt journal's first entry: ``{"op": "restore", "labels": ..., "history": ...}``."""

_CANONICAL_LINE = re.compile(rb'\{"crc":"([0-9a-f]{8})","op":(\{.*\}),"seq":([1-9][0-9]*)\}')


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
    if isinstance(seq, bool) or not isinstance(seq, int) or not isinstance(op, dict) or crc != _checksum(seq, op):
        return None
    return seq, op


def _verified_seq(line: bytes) -> int | None:
    """The number of a complete line whose checksum matches, or None; parses JSON only for non-canonical lines."""
    match = _CANONICAL_LINE.fullmatch(line)
    if match is not None:
        crc, op, seq = match.groups()
        if zlib.crc32(b"[" + seq + b"," + op + b"]") == int(crc, 16):
            return int(seq)
    decoded = _decode_line(line)
    return None if decoded is None else decoded[0]


def _is_restore(line: bytes) -> bool:
    decoded = _decode_line(line)
    return decoded is not None and decoded[1].get("op") == RESTORE_OP


class JournalDamage(DataError):
    """A journal that is not what its writers wrote, with the line where the damage starts.

    Attributes:
        line: the 1-based number of the first bad line, or None (the file is missing or too short).
        lines_after: complete lines after the bad one, which a reader cannot use either.
    """

    def __init__(self, path: str | os.PathLike, problem: str, *, line: int | None = None, lines_after: int = 0):
        super().__init__(path, problem, field=None if line is None else f"line {line}")
        self.line = line
        self.lines_after = lines_after


@dataclass(frozen=True)
class JournalTail:
    """What a read of the journal from some offset found.

    Attributes:
        entries: ``(seq, op)`` of the valid entries after the offset, in order (up to any damage).
        end_offset: the byte offset just after the last valid entry (where the next append goes).
        torn_bytes: bytes of an incomplete last line (no newline) after ``end_offset``; 0 if none.
        torn_zeros: whether those bytes are all zero (what a machine crash leaves, rather than a kill).
        file_size: the journal's size as read.
        end_line: the number of the line that starts at ``end_offset`` (the torn or next line); None
            when the read did not count lines (``whole`` false).
        duplicate_line: the number of a last line that repeats the one before it exactly (skipped).
        damage: the first damage found (None if none): the entries stop before a damaged line.
        crc: the CRC-32 of the file's bytes before ``end_offset`` as checked (see ``Journal.read``), or
            None when the read could not tell it.
    """

    entries: list[tuple[int, dict]]
    end_offset: int
    torn_bytes: int = 0
    torn_zeros: bool = False
    file_size: int = 0
    end_line: int | None = None
    duplicate_line: int | None = None
    damage: JournalDamage | None = None
    crc: int | None = None


class Journal:
    """An append-only journal file.

    Args:
        path: the journal file (created on the first append).
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def read(self, *, offset: int = 0, last_seq: int = 0, whole: bool = False, crc: int | None = None) -> JournalTail:
        """Read the entries after byte ``offset``, which must follow edit number ``last_seq``.

        Args:
            offset: where the entries to read start (0, or the end of a complete line).
            last_seq: the number of the edit whose line ends at ``offset`` (0 at offset 0).
            whole: also check every line before ``offset`` (on opening a project): damage there is
                reported in ``damage`` while the entries after ``offset`` are still read.
            crc: the CRC-32 of the bytes before ``offset`` as they were when last checked (a
                snapshot records it). With ``whole``, bytes that still have it are known intact
                and their lines are not checked one by one (one pass over the bytes instead);
                without ``whole``, the returned ``crc`` continues it over the entries read.

        Returns:
            The tail; damage is returned in it, not raised, so the caller can decide what the
            entries before it are worth.

        Raises:
            DataError: the file exists but cannot be read.
        """
        try:
            with open(self.path, "rb") as f:
                size = os.fstat(f.fileno()).st_size
                if not whole:
                    f.seek(offset)
                data = f.read()
        except FileNotFoundError:
            if offset or last_seq:
                damage = JournalDamage(self.path, f"the journal is missing, but the snapshot records edits up to "
                                       f"{last_seq} in it")
                return JournalTail([], offset, damage=damage)
            return JournalTail([], 0, crc=0)
        except OSError as error:
            raise DataError(self.path, f"cannot read the journal ({error.strerror or error})") from error
        if not whole and size < offset:  # shrunk under a reader that had read up to offset
            return JournalTail([], offset, file_size=size, damage=JournalDamage(
                self.path, f"the journal is {size} bytes, shorter than the {offset} bytes its edits up to {last_seq} "
                "took: it was truncated or replaced"))
        if not whole:
            tail = self._read_tail(data, offset, offset, last_seq, None, None)
            read = memoryview(data)[:tail.end_offset - offset]
            return _with_crc(tail, None if crc is None else zlib.crc32(read, crc))
        if crc is not None and offset <= len(data) and zlib.crc32(memoryview(data)[:offset]) == crc:
            damage = None  # the bytes the snapshot's writer had checked, unchanged
        else:
            damage = self._check_prefix(data, offset, last_seq)
        if damage is not None and (offset > len(data) or (offset and data[offset - 1:offset] != b"\n")):
            return JournalTail([], offset, file_size=len(data), damage=damage)
        # the entries after the offset are read even after damage before it: they may still be intact
        line_number = data.count(b"\n", 0, offset) + 1
        previous = data[data.rfind(b"\n", 0, offset - 1) + 1:offset - 1] if offset else None
        tail = self._read_tail(data, 0, offset, last_seq, line_number, previous)
        if damage is not None:
            return JournalTail(tail.entries, tail.end_offset, tail.torn_bytes, tail.torn_zeros, tail.file_size,
                               tail.end_line, tail.duplicate_line, damage)
        return _with_crc(tail, zlib.crc32(memoryview(data)[:tail.end_offset]))

    def _check_prefix(self, data: bytes, offset: int, last_seq: int) -> JournalDamage | None:
        """Check the lines before ``offset`` (checksums and numbering): the first damage, or None."""
        position, line, expected, previous = 0, 1, 1, None
        while position < offset:
            newline = data.find(b"\n", position, offset)
            if newline < 0:
                if offset > len(data):
                    problem = (f"the journal ends at byte {len(data)}, inside line {line}, but the snapshot records "
                               f"edits up to {last_seq} ending at byte {offset}: the journal was truncated or replaced")
                else:
                    problem = (f"the snapshot records edits up to {last_seq} ending at byte {offset}, but that byte is "
                               f"inside line {line}: the journal was replaced or rewritten")
                return JournalDamage(self.path, problem, line=line)
            text = data[position:newline]
            seq = _verified_seq(text)
            problem = None
            if seq is None:
                problem = "damaged entry (its checksum or JSON does not match)"
            elif line == 1 and seq != 1 and _is_restore(text):
                pass  # a rebuilt journal starts at the snapshot's edit number
            elif seq != expected:
                problem = _numbering_problem(seq, expected, text, previous, line)
            if problem is not None:
                after = data.count(b"\n", newline + 1)
                return JournalDamage(self.path, problem, line=line, lines_after=after)
            expected, previous, position, line = seq + 1, text, newline + 1, line + 1
        if expected - 1 != last_seq:
            problem = (f"the snapshot records edits up to {last_seq} ending at byte {offset}, but the journal's "
                       f"edits up to there end at {expected - 1}: the journal was replaced")
            return JournalDamage(self.path, problem, line=line)
        return None

    def _read_tail(self, data: bytes, start: int, offset: int, last_seq: int, line: int | None,
                   previous: bytes | None) -> JournalTail:
        """Parse the entries of ``data`` (file offset ``start``) from file offset ``offset`` on.

        ``line`` is the number of the line at ``offset`` when known (else it is counted on damage only);
        ``previous`` the line before it, when known, to recognise a repeated last line.
        """
        entries: list[tuple[int, dict]] = []
        position = offset - start
        expected = last_seq + 1
        damage, duplicate = None, None
        while position < len(data):
            newline = data.find(b"\n", position)
            if newline < 0:  # no newline: the last line was cut short (see the module docstring)
                break
            text = data[position:newline]
            decoded = _decode_line(text)
            last = newline + 1 == len(data)
            first = start + position == 0
            problem = None
            if decoded is None:
                problem = "damaged entry (its checksum or JSON does not match)" + (
                    "; the line is complete, so it is not a write cut short by a kill" if last else "")
            elif decoded[0] != expected and not (first and _is_restore(text)):
                if previous is None and not first and not entries:
                    previous = self.line_before(start + position)
                if last and previous is not None and text == previous:
                    duplicate = self._number(line, start + position)
                    break
                problem = _numbering_problem(decoded[0], expected, text, previous, self._number(line, start + position))
            elif decoded[1].get("op") == RESTORE_OP and not first:
                problem = "a restore entry (the start of a rebuilt journal) after the first line"
            if problem is not None:
                damage = JournalDamage(self.path, problem, line=self._number(line, start + position),
                                       lines_after=data.count(b"\n", newline + 1))
                break
            entries.append(decoded)
            expected = decoded[0] + 1
            previous, position = text, newline + 1
            if line is not None:
                line += 1
        torn = b"" if damage is not None or duplicate is not None else data[position:]
        return JournalTail(entries, start + position, len(torn), bool(torn) and not torn.strip(b"\0"),
                           start + len(data), line, duplicate, damage)

    def _number(self, line: int | None, byte_offset: int) -> int:
        return line if line is not None else self._line_number(byte_offset)

    def _line_number(self, byte_offset: int) -> int:
        with open(self.path, "rb") as f:
            return f.read(byte_offset).count(b"\n") + 1

    def append(self, seq: int, op: dict, *, at_offset: int) -> int:
        """Append edit ``seq`` at byte ``at_offset`` (dropping a torn tail there), flush and fsync.

        Returns:
            The offset just after the new entry. When this returns, the edit is on disk.
        """
        return self.append_line(encode_entry(seq, op), at_offset=at_offset)

    def append_line(self, line: bytes, *, at_offset: int) -> int:
        """``append`` of a line made by ``encode_entry`` (for a caller that keeps the bytes' checksum)."""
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
            _fsync_dir(self.path.parent)
        return at_offset + len(line)

    def replace_with_restore(self, line: bytes) -> None:
        """Replace the file atomically by ``line``, the ``restore`` entry (``encode_entry``) of a rebuilt journal."""
        if not line.endswith(b"\n") or not _is_restore(line[:-1]):
            raise ValueError("a rebuilt journal starts with a restore entry")
        atomic_write_bytes(self.path, line)

    def line_before(self, offset: int) -> bytes | None:
        """The complete line that ends just before byte ``offset`` (without its newline), or None."""
        with open(self.path, "rb") as f:
            data = f.read(offset)
        if len(data) < offset or not data.endswith(b"\n"):
            return None
        return data[data.rfind(b"\n", 0, len(data) - 1) + 1:-1]


def _with_crc(tail: JournalTail, crc: int | None) -> JournalTail:
    if tail.damage is not None:
        crc = None
    return JournalTail(tail.entries, tail.end_offset, tail.torn_bytes, tail.torn_zeros, tail.file_size, tail.end_line,
                       tail.duplicate_line, tail.damage, crc)


def _numbering_problem(seq: int, expected: int, text: bytes, previous: bytes | None, line: int) -> str:
    if previous is not None and text == previous:
        return f"repeats line {line - 1} (edit {seq}) byte for byte, and more lines follow"
    return f"edit number {seq} where {expected} was expected (entries lost or duplicated)"


def _fsync_dir(path: Path) -> None:
    dir_fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
