"""The goal check and the decision of benchmarks/ablation.py, on hand-made tables (no clip)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
ablation = pytest.importorskip("ablation")


def _row(detail, corr, ssim, de, lip, flicker):
    return dict(zip(ablation.COLUMNS, (detail, corr, ssim, de, lip, flicker), strict=True))


def _rows(enhance):
    return {
        "enhance": enhance,
        "stats": _row(0.95, 0.50, 0.80, 3.0, 0.85, 1.30),
        "auto": _row(0.95, 0.50, 0.80, 3.0, 0.85, 1.30),
        "matched": _row(0.95, 0.50, 0.80, 3.0, 0.85, 1.30),
        "blend": _row(0.70, 0.60, 0.90, 2.0, 0.80, 0.70),
        "regional_blend": _row(0.80, 0.65, 0.92, 2.5, 0.85, 0.75),
    }


def test_a_mode_that_meets_every_criterion_passes():
    goals = ablation.goal_check(_rows(_row(0.93, 0.61, 0.916, 2.5, 1.0, 1.0)))
    assert goals["enhance"]["passes"] and goals["enhance"]["failed"] == []
    # the baselines' own thresholds: SSIM regional - 0.005, ΔE regional's
    assert goals["enhance"]["criteria"]["ssim"]["min"] == pytest.approx(0.915)
    assert goals["enhance"]["criteria"]["delta_e"]["max"] == pytest.approx(2.5)


def test_shortfalls_are_measured_from_the_bound_crossed():
    goals = ablation.goal_check(_rows(_row(0.85, 0.55, 0.90, 2.7, 1.25, 0.7)))
    c = goals["enhance"]["criteria"]
    assert goals["enhance"]["failed"] == list(ablation.COLUMNS)
    assert c["detail"]["short"] == pytest.approx(0.05)
    assert c["detail_corr"]["short"] == pytest.approx(0.05)  # blend's 0.60
    assert c["ssim"]["short"] == pytest.approx(0.015)  # 0.92 - 0.005 - 0.90
    assert c["delta_e"]["short"] == pytest.approx(0.2)
    assert c["lip_chroma"]["short"] == pytest.approx(0.15)  # above 1.1
    assert c["flicker"]["short"] == pytest.approx(0.1)  # below 0.8
    assert c["flicker"]["relative"] == pytest.approx(0.1 / 0.8)


def test_decision_uses_the_deciding_clips_and_reports_the_others():
    good = _rows(_row(0.93, 0.61, 0.916, 2.5, 1.0, 1.0))
    bad = _rows(_row(0.85, 0.61, 0.916, 2.5, 1.0, 1.0))
    per_clip = {name: ablation.goal_check(bad) for name, *_ in ablation.CONFIGS}
    decided = per_clip | {"both": ablation.goal_check(good)}
    goals = {"a": decided, "b": decided, "c": per_clip}
    d = ablation.decide(goals, ["a", "b"], ["c"])
    assert (d["config"], d["mode"], d["failures_on_decide"]) == ("both", "enhance", 0)
    assert not d["confirmed"]
    assert d["confirmed_on"]["c"]["failed"] == {"detail": pytest.approx(0.05)}


def test_markdown_marks_the_failed_cells_and_the_passing_modes():
    rows = _rows(_row(0.93, 0.61, 0.916, 2.5, 1.0, 1.0))
    entry = {
        "held_out_frames": [5, 9],
        "flicker": "whole clip",
        "track_s": 4.5,
        "build_s": {"none": 60.0, "flow": 70.5},
        "configs": {
            name: {"table": rows, "seconds_frames": 30.0, "seconds_flicker": 200.0}
            for name, *_ in ablation.CONFIGS
        },
    }
    goals = {name: ablation.goal_check(rows) for name, *_ in ablation.CONFIGS}
    text = ablation.markdown({"clips": {"a": entry}, "goal": {"a": goals}})
    assert "| before | enhance ✓ | 0.930 | 0.610 | 0.9160 | 2.500 | 1.000 | 1.000 |" in text
    assert "| before | stats | 0.950 | *0.500* | *0.8000* |" in text
    assert "| a | both | — | detail_corr −0.1, SSIM −0.115" in text
    assert "| a | 4.5 | 60 | 70.5 | 30 | 200 |" in text
