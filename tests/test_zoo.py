"""sb3_ertsq.zoo: every algorithm inside rl-zoo3's train, enjoy, -optimize and plot scripts (docs/zoo.md).

The commands of docs/zoo.md run here with small budgets: as subprocesses of ``python -m sb3_ertsq.zoo`` where the docs
show them, in-process through :func:`sb3_ertsq.zoo.main` where only the arguments matter (faster).
"""

from __future__ import annotations

import csv
import io
import os
import pickle
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from stable_baselines3.common.utils import ConstantSchedule, LinearSchedule

rl_zoo3 = pytest.importorskip("rl_zoo3")
optuna = pytest.importorskip("optuna")

from rl_zoo3 import hyperparams_opt  # noqa: E402

import sb3_ertsq  # noqa: E402
from sb3_ertsq import ERTSQ, QLearning  # noqa: E402
from sb3_ertsq.experiment.registry import ALGORITHMS  # noqa: E402
from sb3_ertsq.experiment.sweep import sampled_names  # noqa: E402
from sb3_ertsq.zoo import main  # noqa: E402

# In-process runs see gymnasium as rl-zoo3's scripts do; the other tests of the worker, unpatched (tests/conftest.py).
pytestmark = pytest.mark.usefixtures("rl_zoo3_time_limit")

ROOT = Path(__file__).resolve().parents[1]
MAZE = "MazeEnv-v0"
STEPS = 3000


def zoo(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``python -m sb3_ertsq.zoo <args>`` in a subprocess that imports this tree, headless; it must succeed."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]), "MPLBACKEND": "Agg"}
    done = subprocess.run(
        [sys.executable, "-m", "sb3_ertsq.zoo", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, f"{args}:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done


def journal(path: Path) -> Any:
    """The Optuna journal file rl-zoo3 writes for ``--storage <path>.log``."""
    from optuna.storages.journal import JournalFileBackend

    return optuna.storages.JournalStorage(JournalFileBackend(str(path)))


def run_dir(logs: Path, algo: str, env_id: str, run: int = 1) -> Path:
    """Where rl-zoo3 puts a run: ``<log folder>/<algo>/<env>_<run>``."""
    return logs / algo / f"{env_id}_{run}"


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The log folder of one ERTS-Q run on the maze through rl-zoo3's train (the paper's YAML, two evaluations)."""
    logs = tmp_path_factory.mktemp("zoo") / "logs"
    zoo("train", "--algo", "ertsq", "--env", MAZE, "-n", str(STEPS), "--seed", "0", "-f", str(logs),
        "--eval-freq", "1500", "--eval-episodes", "2", cwd=logs.parent)  # fmt: skip
    return logs


# ---------------------------------------------------------------------------------------------- the documented commands
def test_train_saves_a_model_that_ertsq_loads_with_the_yaml_settings(trained: Path) -> None:
    """rl-zoo3 saves <log>/ertsq/MazeEnv-v0_1/MazeEnv-v0.zip; ERTSQ.load reads it: learned, with ertsq.yml's settings."""
    run = run_dir(trained, "ertsq", MAZE)
    model = ERTSQ.load(run / f"{MAZE}.zip")
    assert model.num_timesteps == STEPS and np.count_nonzero(model.q_table) > 0
    # Table III through rl-zoo3: β as its ConstantSchedule, lists, null and our own keys as constructor kwargs
    assert isinstance(model.learning_rate, ConstantSchedule) and model.beta == 0.9
    assert model.grid.bins.tolist() == [60, 60] and model.planning_steps == 15 and model.terminal_variance_threshold is None
    config = yaml.load((run / MAZE / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert config["policy"] == "TabularPolicy" and config["state_variance_units"] == "cells"
    assert (run / "evaluations.npz").is_file() and (run / "best_model.zip").is_file()


def test_enjoy_runs_the_trained_agent(trained: Path) -> None:
    """rl-zoo3's enjoy finds the latest run, loads it with ERTSQ.load (custom_objects, device, seed) and plays it."""
    done = zoo("enjoy", "--algo", "ertsq", "--env", MAZE, "-f", str(trained), "--no-render", "-n", "500", cwd=trained)
    assert "Loading latest experiment, id=1" in done.stdout
    assert f"Loading {run_dir(trained, 'ertsq', MAZE) / MAZE}.zip" in done.stdout


def test_plot_scripts_read_the_run(trained: Path) -> None:
    """plot_train reads the Monitor file; all_plots reads the evaluations and writes its post-processed pickle."""
    zoo("plot_train", "-a", "ertsq", "-e", MAZE, "-f", str(trained), cwd=trained)
    done = zoo("all_plots", "-a", "ertsq", "-e", MAZE, "-f", str(trained), "--no-display", "-o", str(trained / "ertsq_maze"),
               cwd=trained)  # fmt: skip
    assert MAZE in done.stdout
    with open(trained / "ertsq_maze.pkl", "rb") as handle:
        results = pickle.load(handle)
    [curve] = results[MAZE].values()  # one curve: ERTSQ (the class name) over the two evaluations
    assert curve["timesteps"].tolist() == [1500, STEPS]


def test_continue_training_loads_the_model_with_the_yaml_settings(trained: Path, tmp_path: Path, capsys) -> None:
    """``-i`` loads the saved model with the entry's settings as load() overrides (rl-zoo3 drops the policy key)."""
    main(["train", "--algo", "ertsq", "--env", MAZE, "-i", str(run_dir(trained, "ertsq", MAZE) / f"{MAZE}.zip"),
          "-n", "500", "--seed", "1", "--eval-freq", "-1", "-f", str(tmp_path), "--verbose", "0"])  # fmt: skip
    assert "Loading pretrained agent" in capsys.readouterr().out
    model = ERTSQ.load(run_dir(tmp_path, "ertsq", MAZE) / f"{MAZE}.zip")
    assert model.num_timesteps == 500 and model.planning_steps == 15


def test_optimize_runs_two_trials_and_writes_the_report_then_a_trial_trains(tmp_path: Path, capsys) -> None:
    """-optimize: two trials of sample_ertsq_params, a report (csv, pkl); --trial-id trains with that trial's values."""
    study = tmp_path / "logs" / "ertsq_maze.log"
    zoo("train", "--algo", "ertsq", "--env", MAZE, "-optimize", "--n-trials", "2", "--n-jobs", "1", "--sampler", "random",
        "--pruner", "none", "-n", "1000", "--n-evaluations", "1", "--eval-episodes", "1", "--seed", "0",
        "-f", str(tmp_path / "logs"), "--storage", str(study), "--study-name", "ertsq_maze", "--no-optim-plots",
        cwd=tmp_path)  # fmt: skip
    [report] = (tmp_path / "logs" / "ertsq").glob("report_MazeEnv-v0_2-trials-1000-random-none_*.csv")
    rows = list(csv.DictReader(report.read_text().splitlines()))
    assert [row["state"] for row in rows] == ["COMPLETE", "COMPLETE"]
    assert {f"params_{name}" for name in sampled_names("ertsq")} <= set(rows[0])
    assert report.with_suffix(".pkl").is_file()
    # rl-zoo3 reads --trial-id 0 as "none" (it tests `if trial_id`): trial 1 is the first one it loads
    main(["train", "--algo", "ertsq", "--env", MAZE, "--storage", str(study), "--study-name", "ertsq_maze",
          "--trial-id", "1", "-n", "500", "--eval-freq", "-1", "--seed", "0", "-f", str(tmp_path / "runs"),
          "--verbose", "0"])  # fmt: skip
    assert "Loading from Optuna study" in capsys.readouterr().out
    model = ERTSQ.load(run_dir(tmp_path / "runs", "ertsq", MAZE) / f"{MAZE}.zip")
    trial = optuna.load_study(study_name="ertsq_maze", storage=journal(study)).trials[1]
    assert (
        model.planning_steps == trial.params["planning_steps"] and model.exploration_rate == trial.params["exploration_rate"]
    )


def test_a_conf_file_of_ones_own_with_lists_null_and_a_lin_schedule(tmp_path: Path) -> None:
    """--conf-file: lists (bins, bounds), null and rl-zoo3's lin_<x> reach the constructor; lin_ is saved and loaded
    back as the SB3 LinearSchedule it equals."""
    conf = tmp_path / "ertsq_cartpole.yml"
    conf.write_text(
        "CartPole-v1:\n"
        "  policy: TabularPolicy\n"
        "  n_timesteps: 1000\n"
        "  learning_rate: lin_0.5\n"
        "  bins: [6, 6, 6, 6]\n"
        "  bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]\n"
        "  terminal_variance_threshold: null\n"
        "  state_variance_units: range\n"
        "  planning_steps: 2\n"
    )
    main(["train", "--algo", "ertsq", "--env", "CartPole-v1", "--conf-file", str(conf), "--seed", "0",
          "--eval-freq", "-1", "-f", str(tmp_path / "logs"), "--verbose", "0"])  # fmt: skip
    model = ERTSQ.load(run_dir(tmp_path / "logs", "ertsq", "CartPole-v1") / "CartPole-v1.zip")
    assert model.num_timesteps == 1000 and model.grid.bins.tolist() == [6, 6, 6, 6] and model.grid.high[1] == 3.0
    assert isinstance(model.learning_rate, LinearSchedule) and model.learning_rate(0.5) == pytest.approx(0.25)


# ---------------------------------------------------------------------------------------------- every algorithm
@pytest.mark.parametrize("algo", list(ALGORITHMS))
def test_every_algorithm_trains_through_rl_zoo3(algo: str, tmp_path: Path) -> None:
    """Each of the six trains on the maze from its own <algo>.yml through rl-zoo3's train, and loads back."""
    main(["train", "--algo", algo, "--env", MAZE, "-n", "300", "--seed", "0", "--eval-freq", "-1",
          "-f", str(tmp_path), "--verbose", "0"])  # fmt: skip
    model = ALGORITHMS[algo].load(run_dir(tmp_path, algo, MAZE) / f"{MAZE}.zip")
    assert type(model) is ALGORITHMS[algo] and model.num_timesteps == 300


@pytest.mark.parametrize("algo", list(ALGORITHMS))
def test_each_algorithm_is_registered_with_its_own_sampler(algo: str) -> None:
    """rl-zoo3 knows the class, and its sampler is sample_<algo>_params: the same names, kwargs the class takes, and
    the converter of --trial-id gives them back from the trial."""
    assert rl_zoo3.ALGOS[algo] is ALGORITHMS[algo]
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
    params = hyperparams_opt.HYPERPARAMS_SAMPLER[algo](trial, 0, 1, {})
    assert list(params) == sampled_names(algo)
    assert hyperparams_opt.HYPERPARAMS_CONVERTER[algo](trial.params) == params
    ALGORITHMS[algo]("MountainCarEnv-v0", seed=0, **params).close()


# ---------------------------------------------------------------------------------------------- mistakes
def test_an_env_missing_from_the_yaml_names_the_envs_it_has() -> None:
    """rl-zoo3's own error only says "not found"; ours names the file and the envs it has, before anything runs."""
    with pytest.raises(SystemExit, match=r"prioritizedertsq.yml has no hyperparameters for CartPole-v1 \(it has: "
                       r"MountainCarEnv-v0, MazeEnv-v0\)"):  # fmt: skip
        main(["train", "--algo", "prioritizedertsq", "--env", "CartPole-v1"])


def test_a_key_the_algorithm_does_not_take_is_named(tmp_path: Path) -> None:
    """An entry key that is neither a constructor argument nor one of rl-zoo3's is refused with the allowed ones."""
    conf = tmp_path / "mine.yml"
    conf.write_text("CartPole-v1:\n  n_timesteps: 100\n  planning_step: 5\n")
    with pytest.raises(SystemExit, match=r"'planning_step', which DynaQ does not take; allowed: policy, .*planning_steps"):
        main(["train", "--algo", "dynaq", "--env", "CartPole-v1", "--conf-file", str(conf)])


def test_continue_training_needs_the_policy_key(tmp_path: Path) -> None:
    """rl-zoo3's -i deletes the entry's policy (a KeyError without one): refused up front, naming the key."""
    conf = tmp_path / "mine.yml"
    conf.write_text("MazeEnv-v0:\n  n_timesteps: 100\n")
    with pytest.raises(SystemExit, match=r"-i \(continue training\) needs policy: TabularPolicy in the entry of MazeEnv-v0"):
        main(["train", "--algo", "qlearning", "--env", MAZE, "--conf-file", str(conf), "-i", str(tmp_path / "model.zip")])


def test_unknown_script_and_help(capsys) -> None:
    """No script prints the usage; an unknown one is refused naming the four."""
    main([])
    assert "python -m sb3_ertsq.zoo {train,enjoy,plot_train,all_plots}" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="unknown script 'plot'; choose one of train, enjoy, plot_train, all_plots"):
        main(["plot"])


def test_load_takes_custom_objects_and_ignores_them() -> None:
    """rl-zoo3's enjoy passes placeholders (learning_rate 0.0, lr_schedule, clip_range): nothing is pickled, so nothing
    is replaced; a value to change goes in the keywords, validated."""
    model = QLearning(MAZE, seed=0, learning_rate=0.3)
    buffer = io.BytesIO()
    model.save(buffer)
    placeholders = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0}
    loaded = QLearning.load(io.BytesIO(buffer.getvalue()), custom_objects=placeholders, device="auto", seed=0)
    assert loaded.learning_rate == 0.3
    with pytest.raises(ValueError, match="custom_objects must be a dict"):
        QLearning.load(io.BytesIO(buffer.getvalue()), custom_objects=["learning_rate"])


def test_importing_sb3_ertsq_zoo_registers_the_envs_too() -> None:
    """The envs are known to rl-zoo3's gym registry lookup (import sb3_ertsq)."""
    import gymnasium as gym

    assert {MAZE, "MountainCarEnv-v0"} <= set(gym.registry) and sb3_ertsq.__version__


def test_params_override_the_entry_and_take_a_lin_schedule(tmp_path: Path) -> None:
    """``-params key:value`` (read as Python by rl-zoo3) beats the YAML entry, as docs/zoo.md shows."""
    main(["train", "--algo", "dynaq", "--env", MAZE, "-n", "300", "--seed", "0", "--eval-freq", "-1", "-f", str(tmp_path),
          "--verbose", "0", "-params", "planning_steps:5", "learning_rate:'lin_0.9'"])  # fmt: skip
    model = sb3_ertsq.DynaQ.load(run_dir(tmp_path, "dynaq", MAZE) / f"{MAZE}.zip")
    assert model.planning_steps == 5 and model.learning_rate(1.0) == pytest.approx(0.9)
