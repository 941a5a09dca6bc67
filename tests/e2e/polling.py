"""``wait_until``: poll a Python-side condition while the browser and the server catch up."""

from __future__ import annotations

import time


def wait_until(predicate, timeout_s: float = 10.0) -> bool:
    """True as soon as ``predicate()`` is; its last value after ``timeout_s`` seconds otherwise."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()
