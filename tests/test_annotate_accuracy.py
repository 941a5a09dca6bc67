"""The issue's accuracy goals, end to end through the engine's Python API, on generated sequences.

Click initialisation, ICP of the scans (or of the templates), export, and the export read back with
the project's NOCS reader, scored against the generator's ground truth (``annotate.sequence_eval``).
The full-size figures (640x480) come from ``python -m annotate.sequence_eval``; these tests run the
same code smaller.
"""

from __future__ import annotations

import pytest

from annotate.sequence_eval import evaluate_sequence


def _check_scans(result: dict) -> None:
    scans = result["scans"]
    assert scans["objects"] == 5
    assert scans["max_rotation_deg"] <= 2.0, scans
    assert scans["max_translation_mm"] <= 5.0, scans
    assert scans["max_size_percent"] <= 5.0, scans
    assert scans["mask_iou"] >= 0.9, scans
    assert scans["nocs_mae"] <= 0.03, scans


def test_tiny_sequence_with_its_poses_meets_the_scan_goals(tiny_sequence, tmp_path):
    result = evaluate_sequence(tiny_sequence, model_kinds=("scans",), withhold_poses=False, export_dir=tmp_path / "out")
    _check_scans(result)
    assert (tmp_path / "out" / "export.json").is_file()


@pytest.fixture(scope="module")
def sequence_60(tmp_path_factory):
    from nocs_studio.synth.sequence import generate_sequence

    root = tmp_path_factory.mktemp("sequence_60")
    generate_sequence(root, frames=60, num_objects=5, scale=0.4, seed=0)  # 256x192, sensor noise
    return root


@pytest.mark.slow
def test_sixty_noisy_frames_with_poses_withheld_meet_the_issue_goals(sequence_60):
    result = evaluate_sequence(sequence_60)
    assert result["frames"] == 60 and result["pose_source"] == "odometry"
    assert result["ate_mm"] <= 10.0
    _check_scans(result)
    templates = result["templates"]
    assert templates["objects"] == 5
    assert templates["max_rotation_deg"] <= 5.0, templates
    assert templates["max_translation_mm"] <= 10.0, templates
    assert templates["max_size_percent"] <= 10.0, templates
    assert templates["mask_iou"] >= 0.85, templates  # the template's shape is not the object's
    assert templates["nocs_mae"] <= 0.03, templates
