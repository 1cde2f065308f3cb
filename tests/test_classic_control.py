"""The classic-control study script: its quick mode runs end to end, its statistics are right, its variants are valid."""

from __future__ import annotations

import math
import statistics
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest
from scripts_util import load_script

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "classic_control.py"


def _load() -> ModuleType:
    return load_script(SCRIPT)


def test_t_interval():
    module = _load()
    values = [1.0, 2.0, 3.0, 4.0, 5.0]
    mean, low, high = module.t_interval(values)
    half = 2.78 * statistics.stdev(values) / math.sqrt(5)
    assert mean == 3.0 and low == pytest.approx(3.0 - half) and high == pytest.approx(3.0 + half)
    assert module.t_interval([7.0]) == (7.0, 7.0, 7.0)


def test_every_variant_builds_its_algorithms():
    """Each variant's settings are accepted by the constructor (a renamed parameter fails here, not in a long run)."""
    module = _load()
    from sb3_ertsq.experiment import ALGORITHMS

    for settings in module.VARIANTS.values():
        for algo, kwargs in settings.items():
            ALGORITHMS[algo]("CartPole-v1", **{**module.ENVS["CartPole-v1"]["grid"], **kwargs}).close()


@pytest.mark.slow
def test_quick_run(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--workers", "1"], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-3000:]
    for env_id in ("MountainCar-v0", "Acrobot-v1", "CartPole-v1"):
        assert f"### {env_id}" in result.stdout
    assert result.stdout.count("| `QLearning` | **") == 3 and result.stdout.count("| `ERTSQ` | **") == 3
