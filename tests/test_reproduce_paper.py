"""Smoke test of the paper-reproduction script: `--quick` writes the raw JSON, the tables and the figures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "reproduce_paper.py"
METHOD_ROWS = ["`QLearning`", "`ERQLearning (time)`", "`ERQLearning (reward)`", "`DynaQ`", "`TreeDynaQ`", "`ERTSQ`"]
SPLIT_ROWS = ["AOM", "MOR", "USS"]


def test_quick_run_writes_every_row(tmp_path: Path) -> None:
    """`reproduce_paper.py --quick --output-dir X` writes results.json, results.md with every row, the figures and the
    engine's paired report."""
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--output-dir", str(tmp_path)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    raw = json.loads((tmp_path / "results.json").read_text())
    assert raw["quick"] and raw["rounds"] == 2
    for env_id in ("MountainCarEnv-v0", "MazeEnv-v0"):
        runs = [run for run in raw["runs"].values() if run["env"] == env_id]
        assert len(runs) == 9  # seven methods (PrioritizedERTSQ too), plus ERTS-Q with MOR and USS (AOM is ERTS-Q's own run)
        for run in runs:
            assert len(run["lengths"]) == 2 and all(len(lengths) == raw["episodes"][env_id] for lengths in run["lengths"])
    assert sorted(raw["partitions"]) == ["aom", "mor", "uss"]
    text = (tmp_path / "results.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    for label in METHOD_ROWS:
        assert sum(label in row for row in rows) == 1, label
    for label in SPLIT_ROWS:
        assert sum(row.startswith(f"| {label}: ") for row in rows) == 2, label  # Tables II and IV
    for name in ("fig9_mountain_car.png", "fig12_maze.png", "fig11_partitions.png"):
        assert (tmp_path / "img" / name).stat().st_size > 0, name
    # the rounds are the experiment engine's records, and its paired report is written beside the page
    paired = (tmp_path / "reports" / "paper.md").read_text()
    assert "paired against `ertsq`" in paired and "(reports/paper.md)" in text
    # the tables re-render from the JSON alone, and a hand-written discussion survives the rewrite
    (tmp_path / "results.md").write_text(text.replace("(Not written yet", "Hand-written. (Not written yet"))
    rerender = subprocess.run(
        [sys.executable, str(SCRIPT), "--from-json", str(tmp_path / "results.json"), "--output-dir", str(tmp_path)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert rerender.returncode == 0, rerender.stderr[-3000:]
    again = (tmp_path / "results.md").read_text()
    assert "Hand-written." in again
    assert again.replace("Hand-written. ", "") == text
