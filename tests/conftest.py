"""Shared fixtures (tiny datasets made once per test session with the project's CAMERA engine) and
the fast default: tests marked ``slow`` or ``browser`` are deselected unless ``--full`` is given
(what ``.ci/run`` runs), ``-m`` chooses, or a test is named by its node id (``FILE::NAME``)."""

from __future__ import annotations

import pathlib

import pytest

_LEFT_OUT = ("slow", "browser")
_LEFT_OUT_KEY = pytest.StashKey[int]()   # how many were deselected, for the summary line


def pytest_addoption(parser):
    parser.addoption("--full", action="store_true",
                     help="also run the tests marked slow or browser (the whole suite, as .ci/run does)")


def _named(config) -> list[tuple[pathlib.Path, str]]:
    """The (file, test name) pairs the command line names with ``FILE::NAME``: those run even if slow."""
    here = config.invocation_params.dir
    named = []
    for arg in config.args:
        if "::" in arg:
            path, name = arg.split("::", 1)
            named.append(((here / path).resolve(), name.split("[")[0]))
    return named


def pytest_collection_modifyitems(config, items):
    if config.getoption("--full") or config.getoption("-m"):
        return
    named = _named(config)
    keep, left_out = [], []
    for item in items:
        slow = any(item.get_closest_marker(m) for m in _LEFT_OUT)
        asked = any(item.path == path and item.nodeid.split("::", 1)[1].startswith(name)
                    for path, name in named)
        (left_out if slow and not asked else keep).append(item)
    if left_out:
        config.hook.pytest_deselected(items=left_out)
        items[:] = keep
        config.stash[_LEFT_OUT_KEY] = len(left_out)


def pytest_terminal_summary(terminalreporter, config):
    count = config.stash.get(_LEFT_OUT_KEY, 0)
    if count:
        terminalreporter.write_line(f"fast subset: {count} slow/browser tests left out; "
                                    "`python -m pytest -q --full` runs the whole suite (as .ci/run does)")


@pytest.fixture(scope="session")
def tiny_camera_dataset(tmp_path_factory):
    """A 4-frame CAMERA-layout dataset (val split, 160x120) with gts/ and obj_models/; treat as read-only."""
    from nocs_studio.synth.generate import generate_dataset

    root = tmp_path_factory.mktemp("tiny_camera")
    generate_dataset(root, split="val", count=4, seed=0, scale=0.25, progress=False)
    return root


@pytest.fixture(scope="session")
def tiny_sequence(tmp_path_factory):
    """An 8-frame generated sequence (test split, 160x120, 5 objects, sensor noise) in the REAL275
    layout, with scans under obj_models/real_test/; returns the dataset root. Treat as read-only."""
    from nocs_studio.synth.sequence import generate_sequence

    root = tmp_path_factory.mktemp("tiny_sequence")
    generate_sequence(root, frames=8, num_objects=5, scale=0.25, seed=0)
    return root
