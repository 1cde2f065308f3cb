"""scripts/toy_text.py: its quick mode tunes (two trials a study) and evaluates on held-out seeds with exact returns."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_quick_mode_tunes_then_reports_exact_returns_against_the_optimum() -> None:
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "toy_text.py"), "--quick"], capture_output=True,
                          text=True, timeout=900, cwd=ROOT)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    out = done.stdout
    # one entry per (method, env) study, carrying the env's gym.make arguments where it has them
    assert out.count("# Tuned by scripts/toy_text.py tune") == 6
    assert "env_kwargs:\n    max_episode_steps: 100" in out
    assert "### FrozenLake-v1 (seeds 2000-2001)" in out and "### CliffWalking-v1 (seeds 2000-2001)" in out
    assert "Optimum (the best stationary policy, exactly): **0.7402**" in out
    assert "Optimum (the best stationary policy, exactly): **-13**" in out
    assert "| `DynaQ` - `QLearning` |" in out
