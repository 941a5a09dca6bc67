"""Loading untrusted pickles (results and GT files from elsewhere) without running their code.

A pickle can name any importable callable and call it, so ``pickle.load`` of a downloaded file is
arbitrary code execution. The restricted unpickler here resolves only the globals that plain data
needs: Python containers and numbers, and numpy arrays, dtypes and scalars under the module names
that numpy 1.x and 2.x write. Anything else is refused before it is called.
"""

from __future__ import annotations

import _compat_pickle
import codecs
import io
import os
import pickle
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ..errors import DataError
from .text import read_bytes

_LATIN1_NAMES = frozenset({"latin1", "latin-1", "iso-8859-1", "iso8859-1", "l1"})


def _latin1_encode(text: str, encoding: str = "latin1") -> bytes:
    """Stand-in for ``_codecs.encode``: protocol-2 pickles rebuild ``bytes`` with it, always latin1."""
    if not isinstance(text, str) or encoding.lower() not in _LATIN1_NAMES:
        raise pickle.UnpicklingError(f"_codecs.encode is allowed only on text with latin1, not {encoding!r}")
    return codecs.encode(text, "latin1")


def _no_int_size(kind: type) -> object:
    """``bytes`` / ``bytearray`` without the ``kind(n)`` form, which would allocate n zero bytes."""

    def build(*args: object) -> object:
        if args and isinstance(args[0], int):
            raise pickle.UnpicklingError(f"{kind.__name__}(int) is not allowed")
        return kind(*args)

    return build


MAX_RANGE_ITEMS = 10_000_000
"""Longest ``range`` a pickle may build: ``set(range(10**9))`` is a 50-byte pickle that takes gigabytes.
Containers written item by item are bounded by the file's own size; a range is the one lazy
sequence the allow-list has, so bounding it bounds every container built from one."""


def _bounded_range(*args: object) -> range:
    """``range`` of at most ``MAX_RANGE_ITEMS`` items."""
    built = range(*args)
    try:
        size = len(built)
    except OverflowError:
        size = MAX_RANGE_ITEMS + 1
    if size > MAX_RANGE_ITEMS:
        raise pickle.UnpicklingError(f"a range of more than {MAX_RANGE_ITEMS} items is not allowed")
    return built


def _numpy_global(name: str) -> object:
    """``numpy._core.multiarray`` attributes by name, whichever numpy is installed."""
    try:
        from numpy._core import multiarray, numeric  # numpy >= 2
    except ImportError:  # numpy 1.x
        from numpy.core import multiarray, numeric
    return {"_reconstruct": multiarray._reconstruct, "scalar": multiarray.scalar,
            "_frombuffer": getattr(numeric, "_frombuffer", None)}[name]


def _allowed_globals() -> dict[tuple[str, str], object]:
    table: dict[tuple[str, str], object] = {
        ("numpy", "ndarray"): np.ndarray,
        ("numpy", "dtype"): np.dtype,
        ("_codecs", "encode"): _latin1_encode,
        ("collections", "OrderedDict"): OrderedDict,
    }
    builtins = {"set": set, "frozenset": frozenset, "complex": complex, "slice": slice,
                "range": _bounded_range, "bytes": _no_int_size(bytes), "bytearray": _no_int_size(bytearray)}
    table.update({("builtins", name): value for name, value in builtins.items()})
    # numpy 1.x writes numpy.core.*, numpy 2.x numpy._core.* (protocol 5 uses numeric._frombuffer).
    for package in ("numpy.core", "numpy._core"):
        table[(f"{package}.multiarray", "_reconstruct")] = _numpy_global("_reconstruct")
        table[(f"{package}.multiarray", "scalar")] = _numpy_global("scalar")
        frombuffer = _numpy_global("_frombuffer")
        if frombuffer is not None:
            table[(f"{package}.numeric", "_frombuffer")] = frombuffer
    return table


class ForbiddenGlobal(pickle.UnpicklingError):
    """A pickle referenced a global outside the allow-list."""

    def __init__(self, module: str, name: str):
        self.qualified_name = f"{module}.{name}"
        super().__init__(f"forbidden global {self.qualified_name}")


class _RestrictedUnpickler(pickle.Unpickler):
    """An unpickler whose ``find_class`` knows only plain data types."""

    _allowed: dict[tuple[str, str], object] | None = None

    def find_class(self, module: str, name: str) -> object:
        # Python 2 names (__builtin__, copy_reg, ...), as the stock find_class maps them.
        if (module, name) in _compat_pickle.NAME_MAPPING:
            module, name = _compat_pickle.NAME_MAPPING[(module, name)]
        else:
            module = _compat_pickle.IMPORT_MAPPING.get(module, module)
        if _RestrictedUnpickler._allowed is None:
            _RestrictedUnpickler._allowed = _allowed_globals()
        try:
            return _RestrictedUnpickler._allowed[(module, name)]
        except KeyError:
            raise ForbiddenGlobal(module, name) from None

    def persistent_load(self, pid: object) -> object:
        raise pickle.UnpicklingError("persistent ids are not allowed")


def safe_loads(data: bytes, *, source: str | os.PathLike = "<bytes>") -> object:
    """Unpickle ``data`` allowing only plain containers, numbers, strings, bytes and numpy data.

    Python-2-era pickles (whose ``str`` objects hold raw bytes such as array buffers) are retried
    with ``encoding="latin1"``, which is how numpy recommends reading them.

    Args:
        data: the pickle bytes.
        source: the file name used in error messages.

    Raises:
        DataError: forbidden global (named in the message), or a corrupt / truncated pickle.
    """
    last_error: Exception | None = None
    for encoding in ("ASCII", "latin1"):
        try:
            return _RestrictedUnpickler(io.BytesIO(data), encoding=encoding).load()
        except ForbiddenGlobal as exc:
            raise DataError(
                source,
                f"refusing to load pickle: {exc} (only plain containers, numbers, strings "
                "and numpy arrays are allowed)",
            ) from None
        except UnicodeDecodeError as exc:  # a Python 2 str with non-ASCII bytes: retry as latin1
            last_error = exc
            continue
        except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError,
                IndexError, KeyError, OverflowError, MemoryError, ImportError) as exc:
            raise DataError(source, f"corrupt or truncated pickle ({type(exc).__name__}: {exc})") from None
    raise DataError(source, f"cannot decode pickle text ({last_error})")


def safe_load_pickle(path: str | os.PathLike) -> object:
    """Read and safely unpickle the file at ``path`` (see ``safe_loads``).

    Raises:
        DataError: missing or unreadable file, forbidden global, corrupt pickle.
    """
    path = Path(path)
    data = read_bytes(path, kind="a pickle file")
    return safe_loads(data, source=path)
