"""The classic-control tuning script: its entries go between their markers, and its quick mode runs end to end (the
evaluation of the entries is experiments/classic-control.yml, tests/test_engine.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from scripts_util import load_script

ROOT = Path(__file__).resolve().parents[1]


def test_put_entry_replaces_the_tuned_block_and_keeps_the_rest(tmp_path):
    tune = load_script(ROOT / "scripts" / "tune_classic_control.py")
    path = tmp_path / "qlearning.yml"
    path.write_text("# the paper's\nMazeEnv-v0:\n  gamma: 0.85\n")
    tune.put_entry(path, "CartPole-v1", "# tuned\nCartPole-v1:\n  bins: 6\n")
    tune.put_entry(path, "Acrobot-v1", "Acrobot-v1:\n  bins: 4\n")
    tune.put_entry(path, "CartPole-v1", "# tuned again\nCartPole-v1:\n  bins: 8\n")
    text = path.read_text()
    assert yaml.safe_load(text) == {"MazeEnv-v0": {"gamma": 0.85}, "CartPole-v1": {"bins": 8}, "Acrobot-v1": {"bins": 4}}
    assert text.startswith("# the paper's\n") and "# tuned\n" not in text and text.count("# begin: tuned") == 2


def test_entry_score_reads_the_best_trials_return_of_that_env_only(tmp_path):
    tune = load_script(ROOT / "scripts" / "tune_classic_control.py")
    path = tmp_path / "ertsq.yml"
    for env_id, score in (("Acrobot-v1", -128.0), ("CartPole-v1", 500.0)):
        tune.put_entry(
            path, env_id, f"# best: trial 3 (seed 3), mean greedy return {score} over 5 episodes.\n{env_id}:\n  bins: 4\n"
        )
    assert tune.entry_score(path, "Acrobot-v1") == -128.0
    assert tune.entry_score(path, "CartPole-v1") == 500.0
    assert tune.entry_score(path, "MountainCar-v0") is None
    assert tune.entry_score(tmp_path / "missing.yml", "Acrobot-v1") is None


@pytest.mark.slow
@pytest.mark.parametrize("representation", ["grid", "tile_coding"])
def test_tuning_quick_run(tmp_path: Path, representation: str) -> None:
    script = ROOT / "scripts" / "tune_classic_control.py"
    result = subprocess.run(
        [sys.executable, str(script), "--quick", "--workers", "1", "--representation", representation],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "### CartPole-v1" in result.stdout and result.stdout.count("# best: trial") == 2
    assert "| `QLearning` | " in result.stdout and "| `ERTSQ` | " in result.stdout
    # each best entry is tile-coded exactly when the studies were
    tiled = ["representation: tile_coding" in block for block in result.stdout.split("# best: trial")[1:]]
    assert len(tiled) == 2 and all(tiled) == any(tiled) == (representation == "tile_coding")


@pytest.mark.slow
def test_tree_model_error_measures_the_learnt_trees_predictions():
    script = load_script(ROOT / "scripts" / "tree_model_error.py")
    grid = script.measure(("MountainCarEnv-v0", 0, 3_000, 300))
    tiles = script.measure(("CartPole-v1", 0, 3_000, 300))
    assert grid["representation"] == "grid" and tiles["representation"] == "tile coding"
    assert grid["tiles_shared"] != grid["tiles_shared"] and 0.0 <= tiles["tiles_shared"] <= 1.0
    for row in (grid, tiles):
        assert 0.0 <= row["same_cell"] <= 1.0 and 0.0 <= row["unknown"] <= 1.0 and row["leaves"] > 1
        # the tree predicts the next state better than "it stays where it is" (error / step 1) on these
        # deterministic dynamics
        assert row["error_per_step"] < 0.5
    assert "| MountainCarEnv-v0 | grid |" in script.table([grid, tiles])
