"""The training command: ``sb3-ertsq train`` / ``scripts/train.py``, its hyperparameters and what a run leaves behind."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import sb3_ertsq
from sb3_ertsq import DynaQ, QLearning
from sb3_ertsq.cli import main
from sb3_ertsq.experiment import ALGORITHMS, ExperimentError, default_hyperparams_file, load_hyperparams, parse_overrides
from sb3_ertsq.experiment.hyperparams import resolve_hyperparams
from sb3_ertsq.experiment.train import CLIError, TrainArgs, save_base, train
from sb3_ertsq.vec_env.native import NATIVE_VEC_ENVS

REPO = Path(__file__).resolve().parents[1]
# the YAML files beside the package imported (a checkout's, or a copy's in scripts/mutation_check.py)
HYPERPARAMS_DIR = Path(sb3_ertsq.__file__).resolve().parent / "hyperparams"


def quick(tmp_path: Path, *extra: str, algo: str = "qlearning", env: str = "MountainCarEnv-v0", steps: int = 3000) -> list:
    """The arguments of a short, quiet run saved under ``tmp_path``."""
    return [
        "train",
        "--algo",
        algo,
        "--env",
        env,
        "--total-timesteps",
        str(steps),
        "--save-path",
        str(tmp_path / "model"),
        "--no-progress-bar",
        *extra,
    ]


def load_config(tmp_path: Path) -> dict:
    return yaml.safe_load((tmp_path / "model.config.yml").read_text())


def test_train_saves_model_config_and_tensorboard(tmp_path):
    """A run saves <save-path>.zip, a full <save-path>.config.yml and a TensorBoard run with the SB3 and planning tags."""
    argv = quick(
        tmp_path,
        "--tensorboard-log",
        str(tmp_path / "runs"),
        "-p",
        "planning_steps=2",
        "--seed",
        "3",
        "--log-interval",
        "1",
        algo="dynaq",
        steps=6000,
    )
    assert main(argv) == 0
    model = DynaQ.load(tmp_path / "model.zip")
    assert model.planning_steps == 2 and model.num_timesteps == 6000
    config = load_config(tmp_path)
    assert config["algo"] == "dynaq" and config["algo_class"] == "DynaQ" and config["env"] == "MountainCarEnv-v0"
    # the YAML's values, the override and the library defaults, all resolved
    assert config["hyperparams"]["learning_rate"] == 0.7 and config["hyperparams"]["planning_steps"] == 2
    assert config["hyperparams"]["initial_q_value"] == 0.0 and config["hyperparams"]["bins"] == [40, 40]
    assert config["seed"] == 3 and config["n_envs"] == 1 and config["total_timesteps"] == 6000
    assert config["hyperparams_file"] == str(HYPERPARAMS_DIR / "dynaq.yml")
    assert set(config["versions"]) >= {"sb3-ertsq", "stable-baselines3", "gymnasium", "numba", "python"}
    assert config["command"].startswith("sb3-ertsq train --algo dynaq") and "planning_steps=2" in config["command"]
    assert config["status"] == "finished" and config["result"]["num_timesteps"] == 6000
    run = Path(config["tensorboard_run"])
    assert run.parent == tmp_path / "runs" and run.name.startswith("MountainCarEnv-v0__dynaq__3__")
    events = EventAccumulator(str(run))
    events.Reload()
    assert {"rollout/ep_len_mean", "time/fps", "train/td_error", "planning/updates"} <= set(events.Tags()["scalars"])


def test_overrides_are_yaml_values():
    """-p values are read as YAML: numbers, lists, null and strings."""
    assert parse_overrides(
        ["bins=[20, 20]", "learning_rate=0.5", "buffer_size=10_000", "bounds=null", "replacement=reward"]
    ) == {"bins": [20, 20], "learning_rate": 0.5, "buffer_size": 10000, "bounds": None, "replacement": "reward"}
    with pytest.raises(ExperimentError, match="key=value"):
        parse_overrides(["learning_rate"])


def test_unknown_hyperparameter_is_named(tmp_path, capsys):
    """An unknown key exits with status 2 and names the key and the allowed ones."""
    with pytest.raises(SystemExit) as exit_info:
        main(quick(tmp_path, "-p", "learning_rat=0.5"))
    assert exit_info.value.code == 2
    message = capsys.readouterr().err
    assert "'learning_rat'" in message and "allowed: policy, learning_rate" in message and "n_timesteps" in message


def test_bad_values_and_names_are_usage_errors(tmp_path, capsys):
    """An out-of-range value, an unknown env id or an unknown algorithm exits with status 2 and says what is wrong."""
    for argv, expected in [
        (quick(tmp_path, "-p", "learning_rate=2"), "learning_rate must lie in"),
        (quick(tmp_path, env="NoSuchEnv-v0"), "unknown env id 'NoSuchEnv-v0'"),
        (quick(tmp_path, algo="sarsa"), "invalid choice: 'sarsa'"),
    ]:
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2
        assert expected in capsys.readouterr().err


def test_env_missing_from_yaml_uses_library_defaults(tmp_path, capsys):
    """A gymnasium env that the YAML lacks trains with the library defaults, with a notice, here in 2 copies."""
    hyperparams = tmp_path / "qlearning.yml"
    hyperparams.write_text("MazeEnv-v0:\n  gamma: 0.85\n")
    model = train(
        TrainArgs(
            algo="qlearning",
            env="MountainCar-v0",
            hyperparams=str(hyperparams),
            total_timesteps=1000,
            n_envs=2,
            progress_bar=False,
            save_path=str(tmp_path / "model"),
            params=["bins=8"],
        )
    )
    assert "has no entry for MountainCar-v0" in capsys.readouterr().err
    assert model.n_envs == 2 and model.learning_rate == 0.5 and model.grid.bins.tolist() == [8, 8]
    assert load_config(tmp_path)["hyperparams"]["learning_rate"] == 0.5


def test_hyperparams_file_and_n_timesteps(tmp_path):
    """--hyperparams reads another file; its n_timesteps and n_envs apply; a missing file is an error."""
    path = tmp_path / "mine.yml"
    path.write_text("MazeEnv-v0:\n  n_timesteps: 1500\n  n_envs: 3\n  exploration_rate: 0.5\n")
    model = train(
        TrainArgs(
            algo="qlearning",
            env="MazeEnv-v0",
            hyperparams=str(path),
            progress_bar=False,
            save_path=str(tmp_path / "model.zip"),
        )
    )
    assert model.num_timesteps == 1500 and model.exploration_rate == 0.5
    # several copies of a built-in env run in its compiled VecEnv
    assert isinstance(model.get_env(), NATIVE_VEC_ENVS["MazeEnv-v0"]) and model.n_envs == 3
    assert (tmp_path / "model.zip").is_file() and load_config(tmp_path)["n_envs"] == 3
    with pytest.raises(CLIError, match="no hyperparameter file"):
        train(TrainArgs(algo="qlearning", env="MazeEnv-v0", hyperparams=str(tmp_path / "none.yml")))


def test_default_hyperparams_found():
    """Each algorithm's YAML is found in sb3_ertsq/hyperparams, and every entry is accepted by its class."""
    for algo, cls in ALGORITHMS.items():
        path = default_hyperparams_file(algo)
        assert path == HYPERPARAMS_DIR / f"{algo}.yml"
        for env_id in ("MountainCarEnv-v0", "MazeEnv-v0"):
            entry, notice = load_hyperparams(path, env_id)
            assert notice is None and "n_timesteps" in resolve_hyperparams(cls, entry, {})


def test_eval_freq_adds_evaluation(tmp_path):
    """--eval-freq evaluates on a separate env and saves evaluations.npz beside the model."""
    main(quick(tmp_path, "--eval-freq", "1000", "--eval-episodes", "1", "-p", "bins=[10,10]", env="MazeEnv-v0"))
    evaluations = np.load(tmp_path / "model_eval" / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [1000, 2000, 3000]


def test_threshold_metric_and_stop(tmp_path):
    """--stop-at-threshold ends the run at the paper's metric, which the configuration records."""
    main(quick(tmp_path, "--episode-length-threshold", "1e9", "--threshold-window", "3", "--stop-at-threshold", steps=100_000))
    result = load_config(tmp_path)["result"]
    assert result["episodes_to_threshold"] == 3 and result["episodes"] == 3 and result["num_timesteps"] < 100_000


def test_interrupted_run_is_saved(tmp_path, monkeypatch):
    """Ctrl-C during learn() still saves the model and marks the configuration interrupted."""

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(QLearning, "learn", interrupted)
    main(quick(tmp_path))
    assert (tmp_path / "model.zip").is_file() and load_config(tmp_path)["status"] == "interrupted"


def test_save_base():
    """The model is <save-path>.zip whether or not --save-path ends in .zip; the default is models/<run name>."""
    assert save_base("runs/ertsq_maze", "r") == Path("runs/ertsq_maze")
    assert save_base("runs/ertsq_maze.zip", "r") == Path("runs/ertsq_maze")
    assert save_base(None, "MazeEnv-v0__ertsq__0__1") == Path("models/MazeEnv-v0__ertsq__0__1")


def test_console_command_and_script(tmp_path):
    """The installed sb3-ertsq command trains; scripts/train.py takes the same arguments."""
    command = shutil.which("sb3-ertsq", path=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))
    if command is None:
        pytest.skip("the sb3-ertsq console script is not installed")
    done = subprocess.run([command, *quick(tmp_path, steps=2000)], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert "saved" in done.stdout and (tmp_path / "model.zip").is_file()
    helped = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "train.py"), "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert helped.returncode == 0 and "--total-timesteps" in helped.stdout and "usage: scripts/train.py" in helped.stdout


def test_hyperparams_folder_from_environment(tmp_path, monkeypatch):
    """$SB3_ERTSQ_HYPERPARAMS is searched before the repository's sb3_ertsq/hyperparams."""
    (tmp_path / "qlearning.yml").write_text("MountainCarEnv-v0:\n  n_timesteps: 800\n  gamma: 0.5\n")
    monkeypatch.setenv("SB3_ERTSQ_HYPERPARAMS", str(tmp_path))
    assert default_hyperparams_file("qlearning") == tmp_path / "qlearning.yml"
    assert default_hyperparams_file("dynaq") == HYPERPARAMS_DIR / "dynaq.yml"
    model = train(TrainArgs(algo="qlearning", env="MountainCarEnv-v0", progress_bar=False, save_path=str(tmp_path / "m")))
    assert model.num_timesteps == 800 and model.gamma == 0.5
