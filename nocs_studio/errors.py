"""User-facing errors: bad input is reported as one line naming the file and the problem."""

from __future__ import annotations

import os


class NocsError(Exception):
    """An error caused by the user's input or environment, shown without a traceback."""


class DataError(NocsError):
    """A file (or folder) that cannot be used, with the field and the problem.

    Args:
        path: the offending file or folder.
        problem: what is wrong, in words.
        field: the field inside the file, when there is one.
    """

    def __init__(self, path: str | os.PathLike, problem: str, *, field: str | None = None):
        self.path = os.fspath(path)
        self.field = field
        self.problem = problem
        where = f"{self.path}: {field}" if field else self.path
        super().__init__(f"{where}: {problem}")

    def __reduce__(self):
        """Pickled whole, message and fields (an error in a worker process reaches the parent as
        itself; the default pickling calls ``__init__`` with the message alone and fails)."""
        return (_restore_error, (self.__class__, self.args, self.__dict__))


def _restore_error(cls: type, args: tuple, state: dict) -> Exception:
    error = cls.__new__(cls)
    error.args = args
    error.__dict__.update(state)
    return error
