"""Writing pickles of numpy data that numpy 1.x, numpy 2.x and the 2019 evaluation code can all load.

numpy 2 pickles arrays and scalars through ``numpy._core.multiarray``, a module that numpy 1.x
(before 1.26, and partly 1.26) cannot import, so a results file written under numpy 2 would break
the public evaluation environments. numpy 2 still resolves the old names
``numpy.core.multiarray._reconstruct`` / ``.scalar`` without a warning (kept for old pickles), so we
write those. The C pickler always names a function by its ``__module__``; only the pure-Python
pickler lets us choose the name written, which is why it is used here (results files are small).
"""

from __future__ import annotations

import io
import pickle

PICKLE_PROTOCOL = 2
"""Protocol 2: readable by every Python 3 (and 2) and writes globals as plain ``GLOBAL`` opcodes."""

_LEGACY_NUMPY_GLOBALS = {
    ("numpy._core.multiarray", "_reconstruct"): "numpy.core.multiarray",
    ("numpy._core.multiarray", "scalar"): "numpy.core.multiarray",
}


class _PortablePickler(pickle._Pickler):  # the pure-Python pickler: its save_global can be overridden
    def save_global(self, obj: object, name: str | None = None) -> None:
        name = name or getattr(obj, "__qualname__", None) or getattr(obj, "__name__", "")
        legacy_module = _LEGACY_NUMPY_GLOBALS.get((getattr(obj, "__module__", None), name))
        if legacy_module is None:
            super().save_global(obj, name)
            return
        self.write(pickle.GLOBAL + f"{legacy_module}\n{name}\n".encode("ascii"))
        self.memoize(obj)


def portable_pickle_bytes(obj: object) -> bytes:
    """Pickle ``obj`` (plain containers, numbers, strings, numpy arrays) for numpy 1.x and 2.x readers."""
    buffer = io.BytesIO()
    _PortablePickler(buffer, protocol=PICKLE_PROTOCOL).dump(obj)
    return buffer.getvalue()
