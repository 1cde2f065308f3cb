"""The classic-control study script: its quick mode runs end to end, its statistics are right, its variants are valid."""

from __future__ import annotations

import math
import statistics
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest
import yaml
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
    for variant, settings in module.VARIANTS.items():
        if variant == "tuned":
            continue  # test_tuned_entries_exist_for_every_algorithm_and_env
        for algo in settings:
            module.make_model(variant, algo, "CartPole-v1", 0).close()


@pytest.mark.parametrize("algo", ["qlearning", "ertsq", "dqn"])
def test_the_first_checkpoint_of_a_longer_run_is_the_shorter_run(algo):
    """A 1-2x run evaluated at 1x gives what a 1x run gives (successive learn() calls learn what one call does, for
    our algorithms and SB3's DQN with rl-zoo3's settings), so one run per seed serves every checkpoint."""
    module = _load()
    variant = "tuned" if algo == "dqn" else "defaults"
    unit = 1_500  # DQN's learning starts after 1,000 steps on CartPole
    short = module.run_one((variant, algo, "CartPole-v1", 3, unit, (1.0,), 3))
    long = module.run_one((variant, algo, "CartPole-v1", 3, unit, (1.0, 2.0), 3))
    assert [row["budget"] for row in long] == [1_500, 3_000] and [row["scale"] for row in long] == [1.0, 2.0]
    assert long[0]["return"] == short[0]["return"]
    assert long[1]["seconds"] >= long[0]["seconds"]  # wall time to the checkpoint, counted from the start


def test_tuned_entries_exist_for_every_algorithm_and_env():
    """The tuned variant reads sb3_ertsq/hyperparams/<algo>.yml: every algorithm has an entry per env that builds."""
    module = _load()
    from sb3_ertsq.experiment import ALGORITHMS

    for env_id in module.ENVS:
        for algo in module.ALGOS:
            settings = module.tuned_settings(algo, env_id)
            assert "bins" in settings
            ALGORITHMS[algo](env_id, **settings).close()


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
def test_tuning_quick_run(tmp_path: Path) -> None:
    script = ROOT / "scripts" / "tune_classic_control.py"
    result = subprocess.run(
        [sys.executable, str(script), "--quick", "--workers", "1"], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "### CartPole-v1" in result.stdout and result.stdout.count("# best: trial") == 2
    assert "| `QLearning` | " in result.stdout and "| `ERTSQ` | " in result.stdout


@pytest.mark.slow
def test_quick_run(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--workers", "1"], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-3000:]
    for env_id in ("MountainCar-v0", "Acrobot-v1", "CartPole-v1"):
        assert f"### {env_id}" in result.stdout
    assert result.stdout.count("| `QLearning` | **") == 3 and result.stdout.count("| `ERTSQ` | **") == 3
