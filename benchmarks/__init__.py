"""Benchmarks behind ``nocs-studio bench NAME``: each prints JSON with its baseline from the same run.

A benchmark is a module ``benchmarks/<name>.py`` whose docstring's first line says what it measures
(``nocs-studio bench --help`` lists them) and whose ``run(*, quick: bool) -> dict`` returns at least
``figure`` (the thing measured), ``baseline`` (measured in the same run), ``ratio`` and ``goals``
(``goal(...)`` records: each goal named, its value and whether it is met); ``run_benchmark`` adds
``meets_goal`` (all of them), the machine and the versions.
"""

from __future__ import annotations

import ast
import importlib
import os
import platform
import sys
import time
from collections.abc import Callable

from nocs_studio.errors import NocsError

BENCHMARKS = ("fit", "eval", "view", "generate", "infer", "annotate")


def describe(name: str) -> str:
    """The first line of ``benchmarks/<name>.py``'s docstring, read without importing the module."""
    path = os.path.join(os.path.dirname(__file__), f"{name}.py")
    with open(path, encoding="utf-8") as f:
        doc = ast.get_docstring(ast.parse(f.read())) or ""
    line = doc.splitlines()[0] if doc else ""
    return line.split(":", 1)[1].strip() if line.startswith("``nocs-studio bench") and ":" in line else line


def goal(name: str, value: float, *, at_most: float | None = None, at_least: float | None = None,
         unit: str = "") -> dict:
    """One named goal: ``{"goal": "<name> <= <target> <unit>", "value": v, "met": bool}``."""
    if (at_most is None) == (at_least is None):
        raise ValueError("give exactly one of at_most and at_least")
    target, sign = (at_most, "<=") if at_most is not None else (at_least, ">=")
    met = value <= target if at_most is not None else value >= target
    return {"goal": f"{name} {sign} {target:g}{' ' + unit if unit else ''}", "value": round(float(value), 4),
            "met": bool(met)}


def goals_summary(result: dict) -> str:
    """One line per goal for the terminal: ``goal: value (met | NOT met)``."""
    return "\n".join(f"goal {g['goal']}: {g['value']:g} ({'met' if g['met'] else 'NOT met'})"
                     for g in result.get("goals", ()))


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
    goals = result.get("goals", [])
    result["meets_goal"] = all(g["met"] for g in goals)
    result["goals_met"] = f"{sum(g['met'] for g in goals)}/{len(goals)}"
    result["machine"] = machine_info()
    return result
