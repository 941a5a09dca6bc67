"""``XXXX_meta.txt``: one line per instance of a frame (the public NOCS format).

CAMERA lines are ``inst_id class_id synset_id model_id``; REAL lines are
``inst_id class_id model_name``. Class id 0 marks a distractor.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ..categories import CLASS_NAMES
from ..errors import DataError
from .atomic import atomic_write_text
from .text import read_text


@dataclass(frozen=True)
class MetaLine:
    """One instance line of a meta file.

    Attributes:
        instance_id: the instance's id in the mask PNG (1-based).
        class_id: NOCS class id, 0 = distractor.
        model_id: CAMERA: the ShapeNet model id; REAL: the instance's model name.
        synset_id: CAMERA: the ShapeNet synset id (e.g. ``"03797390"``); REAL: None.
    """

    instance_id: int
    class_id: int
    model_id: str
    synset_id: str | None = None

    @property
    def model_key(self) -> str:
        """``synset/model`` for CAMERA, the model name for REAL."""
        return f"{self.synset_id}/{self.model_id}" if self.synset_id is not None else self.model_id


def _parse_int(path: Path, text: str, number: int, what: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise DataError(path, f"line {number}: {what} {text!r} is not an integer") from None


def parse_meta_text(text: str, *, source: str | os.PathLike = "<text>") -> list[MetaLine]:
    """Parse the text of a meta file (see ``read_meta``)."""
    path = Path(source)
    lines: list[MetaLine] = []
    seen: set[int] = set()
    for number, raw in enumerate(text.splitlines(), start=1):
        fields = raw.split()
        if not fields:
            continue
        if len(fields) not in (3, 4):
            raise DataError(
                path,
                f"line {number}: expected 'inst_id class_id model_name' (REAL) or "
                f"'inst_id class_id synset_id model_id' (CAMERA), got {len(fields)} columns",
            )
        instance_id = _parse_int(path, fields[0], number, "instance id")
        class_id = _parse_int(path, fields[1], number, "class id")
        if not 1 <= instance_id <= 254:
            raise DataError(path, f"line {number}: instance id {instance_id} outside 1..254 (255 is background)")
        if not 0 <= class_id < len(CLASS_NAMES):
            raise DataError(path, f"line {number}: class id {class_id} outside 0..{len(CLASS_NAMES) - 1}")
        if instance_id in seen:
            raise DataError(path, f"line {number}: instance id {instance_id} appears twice")
        seen.add(instance_id)
        if len(fields) == 4:
            lines.append(MetaLine(instance_id, class_id, model_id=fields[3], synset_id=fields[2]))
        else:
            lines.append(MetaLine(instance_id, class_id, model_id=fields[2]))
    return lines


def read_meta(path: str | os.PathLike) -> list[MetaLine]:
    """Read a ``_meta.txt`` file: CAMERA (4 columns) or REAL (3 columns) lines, blank lines skipped.

    Raises:
        DataError: missing file, wrong column count, non-integer or out-of-range ids, duplicates.
    """
    path = Path(path)
    text = read_text(path)
    return parse_meta_text(text, source=path)


def format_meta_lines(lines: list[MetaLine]) -> str:
    """The text of a meta file for ``lines`` (CAMERA columns where ``synset_id`` is set)."""
    out = []
    for line in lines:
        names = [line.model_id] if line.synset_id is None else [line.synset_id, line.model_id]
        for name in names:
            if not name or any(ch.isspace() for ch in name):
                raise ValueError(f"meta names must be non-empty without whitespace, got {name!r}")
        out.append(" ".join([str(int(line.instance_id)), str(int(line.class_id)), *names]))
    return "".join(f"{row}\n" for row in out)


def write_meta(path: str | os.PathLike, lines: list[MetaLine]) -> None:
    """Write a ``_meta.txt`` file atomically (one line per instance, in the given order)."""
    atomic_write_text(path, format_meta_lines(lines))
