"""``nocs-studio eval`` on bad results folders: exit code 2, one line naming the file, no traceback.

Every error here is raised by ``load_results_dir``, before any scoring.
"""

from __future__ import annotations

import importlib.util
import pickle
import subprocess
import sys

import numpy as np
import pytest

from test_io_results import result_dict

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("nocs_studio.evaluate") is None,
    reason="nocs_studio.evaluate is not there yet (the eval command imports it first)",
)


def _run_eval(folder) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "nocs_studio.cli", "eval", str(folder)],
        capture_output=True, text=True, timeout=60,
    )


def _bad_folders(tmp_path):
    """(folder, file named in the message, words expected) for each kind of bad input."""
    cases = []
    empty = tmp_path / "empty"
    empty.mkdir()
    cases.append((empty, empty, "no results_*.pkl"))
    cases.append((tmp_path / "missing", tmp_path / "missing", "not found"))

    def folder_with(name: str, content: bytes):
        folder = tmp_path / name
        folder.mkdir()
        path = folder / "results_0000.pkl"
        path.write_bytes(content)
        return folder, path

    good = pickle.dumps(result_dict(), protocol=4)
    folder, path = folder_with("truncated", good[: len(good) // 3])
    cases.append((folder, path, "corrupt or truncated pickle"))
    data = result_dict()
    del data["pred_RTs"]
    folder, path = folder_with("missing_field", pickle.dumps(data))
    cases.append((folder, path, "pred_RTs: missing field"))
    data = result_dict()
    data["gt_scales"] = np.zeros((2, 4))
    folder, path = folder_with("wrong_shape", pickle.dumps(data))
    cases.append((folder, path, "gt_scales: expected shape (n, 3)"))
    data = result_dict()
    data["gt_RTs"][0, 3] = [0, 0, 0, 2]
    folder, path = folder_with("last_row", pickle.dumps(data))
    cases.append((folder, path, "gt_RTs: pose 0 has last row [0, 0, 0, 2]"))
    data = result_dict()
    data["pred_scores"][1] = np.nan
    folder, path = folder_with("nan", pickle.dumps(data))
    cases.append((folder, path, "pred_scores: contains NaN"))
    return cases


def test_eval_bad_inputs_exit_2_with_one_line(tmp_path):
    for folder, named, words in _bad_folders(tmp_path):
        proc = _run_eval(folder)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, (folder.name, proc.stderr)
        assert len(lines) == 1, (folder.name, proc.stderr)
        assert str(named) in lines[0] and words in lines[0], (folder.name, lines[0])
        assert "Traceback" not in proc.stderr + proc.stdout
