"""Benchmarks behind ``nocs-studio bench NAME``: each prints JSON with its baseline from the same run.

A benchmark is a module ``benchmarks/<name>.py`` with ``run(*, quick: bool) -> dict`` returning at
least ``figure`` (the thing measured), ``baseline`` (measured in the same run), ``ratio`` and
``goal``; ``run_benchmark`` adds the machine and the versions.
"""

from __future__ import annotations

import importlib
import os
import platform
import sys
import time
from collections.abc import Callable

from nocs_studio.errors import NocsError

BENCHMARKS = ("fit", "eval", "view", "generate", "infer", "annotate")


def machine_info() -> dict:
    """The machine and library versions, so that figures from different runs can be compared."""
    import numpy

    info = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "numpy": numpy.__version__,
    }
    for name in ("scipy", "torch", "open3d"):
        module = sys.modules.get(name)
        if module is not None:
            info[name] = getattr(module, "__version__", "?")
    return info


def median_seconds(fn: Callable[[], object], *, repeat: int, warmup: int = 2) -> float:
    """Median wall time of ``fn()`` over ``repeat`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    times.sort()
    return times[len(times) // 2]


def run_benchmark(name: str, *, quick: bool = False) -> dict:
    """Run ``benchmarks/<name>.py`` and return its JSON-ready result with the machine added."""
    if name not in BENCHMARKS:
        raise NocsError(f"unknown benchmark {name!r} (choose from {', '.join(BENCHMARKS)})")
    module = importlib.import_module(f"benchmarks.{name}")
    result = {"benchmark": name, **module.run(quick=quick)}
    result["machine"] = machine_info()
    return result
