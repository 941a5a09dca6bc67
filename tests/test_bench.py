"""``nocs-studio bench``: every benchmark described in --help, goals named with their values and whether met."""

from __future__ import annotations

import json

import pytest
from benchmarks import BENCHMARKS, describe, goal, goals_summary
from nocs_studio.cli import main


def test_goals_name_their_target_and_say_whether_they_are_met():
    fast = goal("fit per object", 1.5, at_most=2.0, unit="ms")
    assert fast == {"goal": "fit per object <= 2 ms", "value": 1.5, "met": True}
    slow = goal("frames", 4.0, at_least=5.0, unit="frames/s")
    assert slow["goal"] == "frames >= 5 frames/s" and not slow["met"]
    assert goals_summary({"goals": [fast, slow]}).splitlines() == [
        "goal fit per object <= 2 ms: 1.5 (met)", "goal frames >= 5 frames/s: 4 (NOT met)"]
    with pytest.raises(ValueError):
        goal("both", 1.0, at_most=1.0, at_least=0.0)


def test_bench_help_describes_every_benchmark(capsys):
    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    text = capsys.readouterr().out
    for name in BENCHMARKS:
        assert describe(name) and f"  {name:<9} {describe(name)}" in text
    assert describe("infer").startswith("end-to-end frames per second")


@pytest.mark.slow
def test_a_bench_run_reports_each_goal_and_whether_all_are_met(tmp_path, capsys):
    assert main(["bench", "eval", "--quick", "--json", str(tmp_path / "b.json")]) == 0
    result = json.loads((tmp_path / "b.json").read_text())
    assert result["goals"] and all({"goal", "value", "met"} <= set(g) for g in result["goals"])
    assert result["meets_goal"] == all(g["met"] for g in result["goals"])
    assert result["goals_met"] == f"{sum(g['met'] for g in result['goals'])}/{len(result['goals'])}"
    assert "goal evaluate, 40 images, exact protocol <= 0.3 s:" in capsys.readouterr().err
