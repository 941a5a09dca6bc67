"""Reading files with one clear ``DataError`` for a missing, unreadable or wrong kind of file."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import DataError


def read_text(path: str | os.PathLike) -> str:
    """The UTF-8 text of ``path``; a missing, binary or unreadable file raises ``DataError``."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except UnicodeDecodeError:
        raise DataError(path, "not a text file (invalid UTF-8)") from None
    except OSError as exc:
        raise DataError(path, f"cannot read file ({exc.strerror or exc})") from None


def read_bytes(path: str | os.PathLike, *, kind: str) -> bytes:
    """The bytes of ``path``; ``kind`` names what was expected (e.g. "an image file")."""
    path = Path(path)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except IsADirectoryError:
        raise DataError(path, f"is a folder, expected {kind}") from None
    except OSError as exc:
        raise DataError(path, f"cannot read file ({exc.strerror or exc})") from None


def read_json_document(path: str | os.PathLike, *, format_name: str) -> dict:
    """The JSON object of ``path`` whose ``"format"`` field is ``format_name`` (our JSON files say
    what they are); unreadable, not JSON, or another format raises ``DataError``."""
    import json

    path = Path(path)
    try:
        document = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise DataError(path, f"not a readable JSON file ({exc})") from None
    if not isinstance(document, dict) or document.get("format") != format_name:
        raise DataError(path, f'not a {format_name} file (expected a JSON object with "format": "{format_name}")')
    return document
