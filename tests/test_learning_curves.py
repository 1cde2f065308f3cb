"""The learning-curve script of the paper's protocol, as a smoke run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from sb3_ertsq.experiment.protocol import bootstrap_episodes_to_threshold, episodes_to_threshold

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "learning_curves.py"


def test_quick_run_writes_every_method(tmp_path):
    """--quick runs each method for 2 rounds and writes the JSON, table and figure."""
    out = tmp_path / "curves"
    cmd = [sys.executable, str(SCRIPT), "--quick", "--env", "MazeEnv-v0", "--algos", "ertsq", "dynaq", "--output", str(out)]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    data = json.loads(out.with_suffix(".json").read_text())
    assert [s["algo"] for s in data["summaries"]] == ["ertsq", "dynaq"]
    assert all(s["rounds"] == 2 and len(s["mean_curve"]) == 3 for s in data["summaries"])
    assert "mean_leaves" in data["summaries"][0]
    assert out.with_suffix(".png").stat().st_size > 0
    assert "| ertsq |" in out.with_suffix(".md").read_text()


def test_episodes_to_threshold_counts_from_one():
    """The first episode at or below the threshold, 1-based; None when never reached."""
    assert episodes_to_threshold(np.array([900.0, 700.0, 600.0, 500.0]), 600) == 3
    assert episodes_to_threshold(np.array([900.0, 700.0]), 600) is None


def test_bootstrap_interval_brackets_the_point_on_identical_rounds():
    """With identical rounds every resample gives the same crossing, so the interval collapses onto it."""
    lengths = np.tile(np.array([2000.0, 1500.0, 800.0, 550.0, 400.0]), (6, 1))
    assert bootstrap_episodes_to_threshold(lengths, 600) == (4.0, 4.0, 4.0)
    never = bootstrap_episodes_to_threshold(lengths, 100)
    assert never == (6.0, 6.0, 6.0)  # censored at episodes + 1
