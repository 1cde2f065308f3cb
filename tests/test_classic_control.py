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
