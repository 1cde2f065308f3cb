"""Hyperparameter sweeps (sb3_ertsq.experiment.sweep) on a real Optuna journal file, with real worker processes."""

from __future__ import annotations

import contextlib
import csv
import math
import os
import re
import signal
import subprocess
import sys
import uuid
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import optuna
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from optuna.trial import TrialState

from sb3_ertsq.cli import main
from sb3_ertsq.experiment.hyperparams import load_hyperparams, parse_overrides
from sb3_ertsq.experiment.registry import ExperimentError
from sb3_ertsq.experiment.sweep import (
    SAMPLE_PARAMS,
    SweepSettings,
    resolve_storage,
    run_sweep,
    sample_params,
    sampled_names,
    trial_seed,
    trial_seeds,
    trial_value,
)
from sb3_ertsq.experiment.sweep.samplers import constructor_arguments
from sb3_ertsq.experiment.sweep.study import STUDY_SETTINGS_ATTR

ROOT = Path(__file__).resolve().parents[1]


def journal(path: Path) -> optuna.storages.JournalStorage:
    from optuna.storages.journal import JournalFileBackend

    return optuna.storages.JournalStorage(JournalFileBackend(str(path)))


def quiet(message: str) -> None:
    pass


def test_a_sweep_writes_its_results_and_the_best_entry_reproduces_its_value(tmp_path):
    """Three trials on the default journal file; the best YAML entry, trained with the trial's seed through the
    hyperparameter loader, gives exactly the trial's value (the round trip of issue 11)."""
    settings = SweepSettings(
        "qlearning", "MountainCarEnv-v0", n_trials=3, n_timesteps=40_000, n_evaluations=2, output_dir=str(tmp_path)
    )
    study = run_sweep(settings, log=quiet)
    trials = study.get_trials()
    assert len({t.value for t in trials}) > 1  # the settings matter: the round trip below is not a tie
    assert [t.number for t in trials] == [0, 1, 2]
    assert all(t.state == TrialState.COMPLETE for t in trials)
    assert [t.user_attrs["seed"] for t in trials] == [0, 1, 2]
    assert (tmp_path / "study.log").stat().st_size > 0
    rows = list(csv.DictReader((tmp_path / "trials.csv").read_text().splitlines()))
    assert [row["state"] for row in rows] == ["COMPLETE"] * 3
    entry, notice = load_hyperparams(tmp_path / "qlearning.yml", "MountainCarEnv-v0")
    assert notice is None and entry["n_timesteps"] == 40_000 and entry["policy"] == "TabularPolicy"
    for key in ("n_timesteps", "policy"):
        entry.pop(key)
    best = study.best_trial
    assert trial_value(settings, entry, best.user_attrs["seed"]) == best.value
    for plot in ("history.png", "importance.png"):
        assert (tmp_path / plot).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_trial_of_several_seeds_is_the_mean_of_its_seeds_scores(tmp_path):
    settings = SweepSettings(
        "qlearning",
        "MountainCarEnv-v0",
        n_trials=2,
        n_timesteps=40_000,
        n_evaluations=2,
        seeds_per_trial=3,
        pruner="none",
        output_dir=str(tmp_path),
        # the sampler is seeded per process: a step size this large learns within the budget from any seed, so the
        # seeds' scores differ (a small one can fail to reach the goal from all three: -2000 each)
        search={"learning_rate": [0.5, 0.6], "gamma": [0.9, 0.95]},
    )
    study = run_sweep(settings, log=quiet)
    trials = study.get_trials()
    assert [t.user_attrs["seeds"] for t in trials] == [[0, 1, 2], [3, 4, 5]] == [trial_seeds(0, k, 3) for k in (0, 1)]
    for trial in trials:
        values = trial.user_attrs["seed_values"]
        assert len(set(values)) > 1  # the seeds differ: the mean is not one seed's score
        assert trial.value == pytest.approx(float(np.mean(values)))
        # each seed's score is the run that seed alone gives
        arguments = dict(trial.params)
        assert values[2] == trial_value(settings, arguments, trial.user_attrs["seeds"][2])
    assert "seeds [" in (tmp_path / "qlearning.yml").read_text().splitlines()[0]
    assert study.user_attrs[STUDY_SETTINGS_ATTR]["seeds_per_trial"] == 3
    assert trial_seeds(7, 4) == [trial_seed(7, 4)]  # one seed per trial: the seeds of before
    with pytest.raises(ExperimentError, match="seeds_per_trial must be an int >= 1"):
        SweepSettings("qlearning", "MountainCarEnv-v0", seeds_per_trial=0)


def test_rerunning_the_command_resumes_the_study_within_the_total_budget(tmp_path):
    args = ["sweep", "--algo", "qlearning", "--env", "MountainCarEnv-v0", "--n-timesteps", "2000", "--n-evaluations", "1"]
    args += ["--output-dir", str(tmp_path), "--n-trials", "2", "--max-total-trials", "3"]
    assert main(args) == 0
    assert main(args) == 0  # resumes: one more trial reaches the study's budget of 3
    study = optuna.load_study(study_name="qlearning_MountainCarEnv-v0", storage=journal(tmp_path / "study.log"))
    assert len(study.get_trials(states=(TrialState.COMPLETE,))) == 3
    assert main(args) == 0  # nothing left to do
    assert len(study.get_trials()) == 3


@pytest.mark.parametrize(
    ("changed", "named"),
    [
        (["--n-timesteps", "3000"], "--n-timesteps 2000 (now 3000)"),
        (["-p", "bins=20"], '-p {} (now {"bins": 20})'),
        (["--search", "bins=[6, 10]"], "--search"),
        (["--seed", "5"], "--seed 0 (now 5)"),
    ],
)
def test_a_study_run_again_with_other_settings_is_refused_unless_continued(tmp_path, capsys, changed, named):
    """Its trials would mix two budgets or search spaces: refused as a usage error naming what differs, before any
    trial runs; --continue goes on (the study keeps its first record); the first settings go on without a word."""
    args = ["sweep", "--algo", "qlearning", "--env", "MazeEnv-v0", "--n-timesteps", "2000", "--n-evaluations", "1"]
    args += ["--output-dir", str(tmp_path), "--n-trials", "1"]
    assert main(args) == 0
    with pytest.raises(SystemExit) as refused:
        main([*args, *changed])
    assert refused.value.code == 2
    error = capsys.readouterr().err
    assert "usage: sb3-ertsq sweep" in error and named in error and "--continue" in error, error
    study = optuna.load_study(study_name="qlearning_MazeEnv-v0", storage=journal(tmp_path / "study.log"))
    assert len(study.get_trials()) == 1
    assert main([*args, *changed, "--continue"]) == 0
    assert named in capsys.readouterr().out
    assert main(args) == 0
    assert len(study.get_trials()) == 3
    assert study.user_attrs["sb3_ertsq_study_settings"]["n_timesteps"] == 2000


def test_a_pruner_that_always_prunes_prunes_every_trial(tmp_path):
    settings = SweepSettings("dynaq", "MazeEnv-v0", n_trials=2, n_timesteps=2_000, n_evaluations=4, output_dir=str(tmp_path))
    study = run_sweep(settings, pruner=optuna.pruners.ThresholdPruner(lower=math.inf), log=quiet)
    assert [t.state for t in study.get_trials()] == [TrialState.PRUNED, TrialState.PRUNED]
    assert not (tmp_path / "dynaq.yml").exists()  # no completed trial, no best entry
    assert all(len(t.intermediate_values) == 1 for t in study.get_trials())  # stopped at the first report


class NaNRewardEnv(gym.Env):
    """A 1-D env whose third step gives a NaN reward."""

    observation_space = gym.spaces.Box(0.0, 1.0, shape=(1,))
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.5], dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        reward = math.nan if self.t == 3 else 0.0
        return np.array([0.5], dtype=np.float32), reward, False, self.t >= 10, {}


def test_a_failing_trial_is_recorded_with_its_reason_and_the_sweep_goes_on(tmp_path):
    gym.register("NaNRewardTestEnv-v0", entry_point=NaNRewardEnv)
    try:
        settings = SweepSettings("qlearning", "NaNRewardTestEnv-v0", n_trials=2, n_timesteps=500, output_dir=str(tmp_path))
        study = run_sweep(settings, log=quiet)
    finally:
        gym.registry.pop("NaNRewardTestEnv-v0")
    trials = study.get_trials()
    assert [t.state for t in trials] == [TrialState.FAIL, TrialState.FAIL]
    assert all("NonFiniteValueError" in t.user_attrs["fail_reason"] for t in trials)
    rows = list(csv.DictReader((tmp_path / "trials.csv").read_text().splitlines()))
    assert all("reward" in row["fail_reason"] for row in rows)


def test_other_envs_are_scored_by_the_greedy_return(tmp_path):
    settings = SweepSettings(
        "qlearning",
        "CartPole-v1",
        n_trials=1,
        n_timesteps=2_000,
        n_evaluations=2,
        output_dir=str(tmp_path),
        fixed={"bins": 6, "bounds": [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]},
    )
    assert not settings.paper_metric
    study = run_sweep(settings, log=quiet)
    trial = study.best_trial
    assert 8 <= trial.value <= 500  # a CartPole return
    assert len(trial.intermediate_values) == 2
    entry = yaml.safe_load((tmp_path / "qlearning.yml").read_text())["CartPole-v1"]
    assert entry["bins"] == 6 and entry["bounds"][0][1] == -3.0


def test_env_kwargs_make_every_env_of_the_sweep_and_land_in_the_entry_that_train_reads(tmp_path):
    """CliffWalking has no time limit, so a greedy policy that circles would never end its evaluation episode:
    ``--env-kwargs max_episode_steps=30`` bounds every env the trials make, and the best entry carries it, so that
    ``sb3-ertsq train --hyperparams`` makes the same env."""
    args = ["sweep", "--algo", "qlearning", "--env", "CliffWalking-v1", "--n-trials", "2", "--n-timesteps", "300"]
    args += ["--n-evaluations", "1", "--output-dir", str(tmp_path), "--env-kwargs", "max_episode_steps=30"]
    assert main(args) == 0
    study = optuna.load_study(study_name="qlearning_CliffWalking-v1", storage=journal(tmp_path / "study.log"))
    assert all(t.state == TrialState.COMPLETE for t in study.get_trials())
    assert all(-30 * 100 <= t.value <= -13 for t in study.get_trials())  # an episode of at most 30 steps
    assert study.user_attrs[STUDY_SETTINGS_ATTR]["env_kwargs"] == {"max_episode_steps": 30}
    entry = yaml.safe_load((tmp_path / "qlearning.yml").read_text())["CliffWalking-v1"]
    assert entry["env_kwargs"] == {"max_episode_steps": 30}
    save = tmp_path / "trained"
    assert main(["train", "--algo", "qlearning", "--env", "CliffWalking-v1", "--hyperparams", str(tmp_path / "qlearning.yml"),
                 "--total-timesteps", "200", "--save-path", str(save), "--eval-freq", "0"]) == 0  # fmt: skip
    assert yaml.safe_load(save.with_suffix(".config.yml").read_text())["env_kwargs"] == {"max_episode_steps": 30}
    with pytest.raises(ExperimentError, match="--env-kwargs expects key=value"):
        SweepSettings("qlearning", "CliffWalking-v1", env_kwargs=parse_overrides(["max_episode_steps"], "--env-kwargs"))


def test_an_env_without_a_time_limit_has_its_evaluation_episodes_cut_instead_of_hanging_the_sweep(tmp_path):
    """CliffWalking-v1 with no --env-kwargs: a barely trained greedy policy walks into a wall for ever; the trial's
    evaluation episode is cut at EVALUATION_STEP_LIMIT steps (-1 each) and the sweep ends."""
    from sb3_ertsq.experiment.sweep.study import EVALUATION_STEP_LIMIT

    args = ["--algo", "qlearning", "--env", "CliffWalking-v1", "--n-trials", "1", "--n-timesteps", "20"]
    args += ["--n-evaluations", "1", "--n-eval-episodes", "1", "--output-dir", str(tmp_path)]
    done = subprocess.run([sys.executable, "-m", "sb3_ertsq.cli", "sweep", *args], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    study = optuna.load_study(study_name="qlearning_CliffWalking-v1", storage=journal(tmp_path / "study.log"))
    [trial] = study.get_trials()
    assert trial.state == TrialState.COMPLETE and trial.value <= -EVALUATION_STEP_LIMIT  # -1 (or -100) per step: cut


def test_search_adds_a_categorical_parameter_that_lands_in_the_best_entry(tmp_path):
    """``--search bins=[4, 6]``: every trial draws bins from the choices, and the best entry holds the drawn value."""
    args = ["sweep", "--algo", "qlearning", "--env", "CartPole-v1", "--n-timesteps", "1000", "--n-evaluations", "1"]
    args += ["--output-dir", str(tmp_path), "--n-trials", "3", "--sampler", "random", "--search", "bins=[4, 6]"]
    args += ["-p", "bounds=[[-2.4, -3, -0.21, -3.5], [2.4, 3, 0.21, 3.5]]"]
    assert main(args) == 0
    study = optuna.load_study(study_name="qlearning_CartPole-v1", storage=journal(tmp_path / "study.log"))
    assert all(t.params["bins"] in (4, 6) for t in study.get_trials())
    entry = yaml.safe_load((tmp_path / "qlearning.yml").read_text())["CartPole-v1"]
    assert entry["bins"] == study.best_trial.params["bins"] and entry["bounds"][1] == [2.4, 3, 0.21, 3.5]


def test_a_dotted_search_name_sets_a_value_inside_a_dict_argument(tmp_path):
    """``--search policy_kwargs.representation_kwargs.tilings=[2, 4]`` with ``-p policy_kwargs=...``: each trial's
    model has the drawn tilings, and the best entry nests them where the constructor takes them."""
    tilings = "policy_kwargs.representation_kwargs.tilings"
    args = ["sweep", "--algo", "qlearning", "--env", "MountainCar-v0", "--n-timesteps", "1000", "--n-evaluations", "1"]
    args += ["--output-dir", str(tmp_path), "--n-trials", "3", "--sampler", "random", "--search", f"{tilings}=[2, 4]"]
    args += ["-p", "policy_kwargs={representation: tile_coding, representation_kwargs: {tiles: 5}}"]
    assert main(args) == 0
    study = optuna.load_study(study_name="qlearning_MountainCar-v0", storage=journal(tmp_path / "study.log"))
    assert {t.params[tilings] for t in study.get_trials()} <= {2, 4}
    entry = yaml.safe_load((tmp_path / "qlearning.yml").read_text())["MountainCar-v0"]
    assert entry["policy_kwargs"] == {
        "representation": "tile_coding",
        "representation_kwargs": {"tiles": 5, "tilings": study.best_trial.params[tilings]},
    }
    assert tilings not in entry


def test_constructor_arguments_nest_dotted_names_without_touching_the_fixed_ones():
    fixed = {"bins": 6, "policy_kwargs": {"representation": "tile_coding"}}
    arguments = constructor_arguments(fixed, {"policy_kwargs.representation_kwargs.tilings": 8, "gamma": 0.9})
    assert arguments == {
        "bins": 6,
        "gamma": 0.9,
        "policy_kwargs": {"representation": "tile_coding", "representation_kwargs": {"tilings": 8}},
    }
    assert fixed == {"bins": 6, "policy_kwargs": {"representation": "tile_coding"}}
    with pytest.raises(ValueError, match=r"bins\.x: bins is 6, not a dict of arguments"):
        constructor_arguments(fixed, {"bins.x": 1})


@pytest.mark.parametrize(
    ("search", "fixed", "message"),
    [
        ({"policy_kwargs..tilings": [2]}, None, "a dotted name is argument.key"),
        ({"bins": [4, 6]}, {"bins": 6}, "-p bins=... fixes it"),
        ({"bins": 6}, None, "non-empty list"),
        ({"bins": []}, None, "non-empty list"),
        ({"bins": [[4, 4], 6]}, None, "non-empty list"),
    ],
)
def test_search_refuses_what_it_cannot_search(search, fixed, message):
    with pytest.raises(ExperimentError, match=message):
        SweepSettings("qlearning", "CartPole-v1", search=search, fixed=fixed)


def test_search_replaces_the_range_of_a_parameter_the_sampler_searches():
    search = {"gamma": [0.99, 1.0], "trace_decay": [0.0, 0.9]}
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(20):
        trial = study.ask()
        params = sample_params(trial, "qlearning", search)
        assert params["gamma"] in (0.99, 1.0) and params["trace_decay"] in (0.0, 0.9)
        assert isinstance(trial.distributions["gamma"], optuna.distributions.CategoricalDistribution)
        assert trial.distributions["gamma"].choices == (0.99, 1.0)
        assert 0.05 <= params["learning_rate"] <= 1.0  # the sampler's own ranges elsewhere
        study.tell(trial, 0.0)
    seen = {trial.params["gamma"] for trial in study.trials}
    assert seen == {0.99, 1.0}
    SweepSettings("qlearning", "CartPole-v1", search=search)  # accepted


def test_sampled_names_are_what_each_sampler_searches():
    for algo, sample in SAMPLE_PARAMS.items():
        trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
        sample(trial)
        assert sampled_names(algo) == list(trial.params)


def test_every_sampler_gives_arguments_the_constructor_takes():
    from sb3_ertsq.experiment import ALGORITHMS

    assert set(SAMPLE_PARAMS) == set(ALGORITHMS)  # every --algo can be swept
    for algo, sample in SAMPLE_PARAMS.items():
        for seed in range(3):
            trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed)).ask()
            ALGORITHMS[algo]("MountainCarEnv-v0", **sample(trial)).close()


def test_storage_choices(tmp_path):
    assert isinstance(resolve_storage(None, tmp_path, 1), optuna.storages.JournalStorage)
    assert isinstance(resolve_storage(str(tmp_path / "x.log"), tmp_path, 1), optuna.storages.JournalStorage)
    assert resolve_storage("postgresql://u@h/db", tmp_path, 4) == "postgresql://u@h/db"
    with pytest.warns(UserWarning, match="database is locked"):
        resolve_storage(f"sqlite:///{tmp_path}/s.db", tmp_path, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        resolve_storage(f"sqlite:///{tmp_path}/s.db", tmp_path, 1)
    from sb3_ertsq.experiment import ExperimentError

    with pytest.raises(ExperimentError, match=r"ending in \.log"):
        resolve_storage("study.db", tmp_path, 1)


@pytest.mark.slow
def test_four_worker_processes_share_one_journal_study(tmp_path):
    """Four processes, really concurrent, on one journal file: the budget is met, trial numbers are unique, every
    trial finished COMPLETE."""
    command = [sys.executable, str(ROOT / "scripts" / "sweep.py")]
    args = ["--algo", "qlearning", "--env", "MazeEnv-v0", "--n-trials", "2", "--n-timesteps", "3000"]
    args += ["--n-evaluations", "1", "--output-dir", str(tmp_path), "--study-name", "shared"]
    workers = [
        subprocess.Popen([*command, *args], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in range(4)
    ]
    for worker in workers:
        _, err = worker.communicate(timeout=600)
        assert worker.returncode == 0, err.decode()[-3000:]
    study = optuna.load_study(study_name="shared", storage=journal(tmp_path / "study.log"))
    trials = study.get_trials()
    assert len(trials) == 8
    assert sorted(t.number for t in trials) == list(range(8))
    assert all(t.state == TrialState.COMPLETE for t in trials)
    assert len({t.user_attrs["seed"] for t in trials}) == 8


# ---------------------------------------------------------------------------------------------- dead workers, Ctrl-C
INTERACTIVE_SIGINT = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler)"
RUN_SWEEP_SCRIPT = (
    f"{INTERACTIVE_SIGINT}; import runpy, sys; sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')"
)


def _start_long_worker(tmp_path: Path) -> subprocess.Popen:
    args = ["--algo", "qlearning", "--env", "MazeEnv-v0", "--n-trials", "1", "--n-timesteps", str(10**9)]
    args += ["--n-evaluations", "1000", "--output-dir", str(tmp_path), "--study-name", "s"]
    return subprocess.Popen(
        [sys.executable, "-c", RUN_SWEEP_SCRIPT, str(ROOT / "scripts" / "sweep.py"), *args],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _wait_running(tmp_path: Path, timeout: float = 120.0) -> optuna.Study:
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (tmp_path / "study.log").exists():
            try:
                study = optuna.load_study(study_name="s", storage=journal(tmp_path / "study.log"))
            except KeyError:  # the journal exists, the worker has not written the study into it yet
                time.sleep(0.2)
                continue
            running = study.get_trials(states=(TrialState.RUNNING,))
            if running and "heartbeat" in running[0].user_attrs:
                return study
        time.sleep(0.2)
    raise AssertionError("no trial started")


def _signal_mid_trial(tmp_path: Path, sig: int, attempts: int = 1) -> tuple[optuna.Study, int]:
    """Start a worker on a long trial, send it ``sig`` once the trial runs (again every 15 s, ``attempts`` times in
    all); the study and the worker's exit status."""
    worker = _start_long_worker(tmp_path)
    try:
        study = _wait_running(tmp_path)
        for _ in range(attempts):
            worker.send_signal(sig)
            try:
                worker.wait(timeout=15)
                break
            except subprocess.TimeoutExpired:
                continue
        worker.wait(timeout=30)
    finally:
        worker.kill()
        worker.wait(timeout=30)  # reaped: a test that fails here leaves no running process behind
    return study, worker.returncode


def test_a_killed_workers_trial_is_failed_and_retried_with_its_parameters(tmp_path):
    """SIGKILL mid-trial leaves the trial RUNNING in the journal; the next worker fails it with the reason and runs it
    again with the same parameters and seed; the dead trial does not count against --max-total-trials."""

    study, _ = _signal_mid_trial(tmp_path, signal.SIGKILL)
    dead = study.get_trials(states=(TrialState.RUNNING,))[0]
    settings = SweepSettings(
        "qlearning", "MazeEnv-v0", n_trials=1, max_total_trials=1, n_timesteps=2_000, study_name="s", output_dir=str(tmp_path),
        continue_study=True,  # a shorter budget than the killed worker's endless one
    )  # fmt: skip
    study = run_sweep(settings, log=quiet)
    trials = study.get_trials()
    assert [t.state for t in trials] == [TrialState.FAIL, TrialState.COMPLETE]
    assert "died" in trials[0].user_attrs["fail_reason"] and trials[0].user_attrs["reaped"]
    assert trials[1].params == dead.params and trials[1].user_attrs["retry_of"] == dead.number
    assert trials[1].user_attrs["seed"] == dead.user_attrs["seed"]


def test_a_trial_whose_heartbeat_stopped_is_reaped(tmp_path):
    """A RUNNING trial of a worker elsewhere (another host) is failed once its heartbeat is older than the grace."""
    import time

    from sb3_ertsq.experiment.sweep import reap_dead_trials

    study = optuna.create_study(study_name="h", storage=journal(tmp_path / "h.log"), direction="maximize")
    fresh, stale = study.ask(), study.ask()
    for trial, beat in ((fresh, time.time()), (stale, time.time() - 100)):
        trial.suggest_float("learning_rate", 0.1, 1.0)
        trial.set_user_attr("worker", "another-host:1")
        trial.set_user_attr("heartbeat", beat)
    assert reap_dead_trials(study, grace=30.0, log=quiet) == [stale.number]
    states = {t.number: t.state for t in study.get_trials()}
    assert states[fresh.number] == TrialState.RUNNING and states[stale.number] == TrialState.FAIL
    assert len(study.get_trials(states=(TrialState.WAITING,))) == 1  # queued again


@pytest.mark.slow
def test_a_paused_worker_whose_trial_was_taken_drops_it_and_goes_on(tmp_path):
    """A worker stopped (SIGSTOP, a laptop's suspend) past the grace period has its trial reaped and retried by
    another; when it resumes it drops that trial with a warning and runs the rest of its --n-trials (exit 0)."""
    import time

    args = ["--algo", "qlearning", "--env", "MazeEnv-v0", "--n-trials", "2", "--n-timesteps", "400000"]
    args += ["--n-evaluations", "200", "--output-dir", str(tmp_path), "--study-name", "s"]
    args += ["--heartbeat-interval", "0.5", "--grace-period", "2"]
    paused = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "sweep.py"), *args],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        taken = _wait_running(tmp_path).get_trials(states=(TrialState.RUNNING,))[0]
        paused.send_signal(signal.SIGSTOP)
        time.sleep(3)  # silent past the grace period
        other = SweepSettings("qlearning", "MazeEnv-v0", n_trials=1, n_timesteps=2000, study_name="s",
                              output_dir=str(tmp_path), heartbeat_interval=0.5, grace_period=2,
                              continue_study=True)  # (a shorter budget than the paused worker's)  # fmt: skip
        run_sweep(other, log=quiet)  # reaps the paused worker's trial, and runs its retry
        paused.send_signal(signal.SIGCONT)
        _, err = paused.communicate(timeout=300)
    finally:
        paused.kill()
    assert paused.returncode == 0, err[-3000:]
    assert "was taken over by another worker" in err and "goes on with 2 more trial(s)" in err, err[-3000:]
    assert "Traceback" not in err
    study = optuna.load_study(study_name="s", storage=journal(tmp_path / "study.log"))
    trials = {t.number: t for t in study.get_trials()}
    assert trials[taken.number].state == TrialState.FAIL and trials[taken.number].user_attrs["reaped"]
    retry = [t for t in trials.values() if t.user_attrs.get("retry_of") == taken.number]
    assert len(retry) == 1 and retry[0].state == TrialState.COMPLETE
    # the paused worker's own trials: the taken one, then its two trials (the taken one does not count)
    own = [t for t in trials.values() if t.user_attrs.get("worker") == trials[taken.number].user_attrs["worker"]]
    assert sorted(t.state for t in own) == sorted([TrialState.FAIL, TrialState.COMPLETE, TrialState.COMPLETE])
    assert not study.get_trials(states=(TrialState.RUNNING,))


def test_a_pid_is_trusted_only_in_its_own_pid_namespace_and_boot(tmp_path):
    """A RUNNING trial of a worker on this hostname whose PID does not exist here is reaped at once only when the
    worker was in this PID namespace and boot; one in another namespace (a container sharing the hostname) lives on
    while its heartbeat is fresh; one from before the last boot is dead whatever its PID."""
    import socket
    import time

    from sb3_ertsq.experiment.sweep import reap_dead_trials
    from sb3_ertsq.experiment.sweep.storage import BOOT_ID, PID_NAMESPACE

    assert PID_NAMESPACE is not None and BOOT_ID is not None  # Linux: the identities are read
    gone_pid = 2**22 + 12345  # above Linux's pid_max limit (2**22): no process has it
    host = socket.gethostname()
    study = optuna.create_study(study_name="ns", storage=journal(tmp_path / "ns.log"), direction="maximize")
    cases = {
        "same namespace": (PID_NAMESPACE, BOOT_ID, True),
        "another namespace": ("pid:[1]", BOOT_ID, False),
        "an older version's trial": (None, None, False),
        "before the last boot": (PID_NAMESPACE, "another-boot", True),
    }
    trials = {}
    for what, (namespace, boot, _) in cases.items():
        trial = study.ask()
        trial.suggest_float("learning_rate", 0.1, 1.0)
        trial.set_user_attr("worker", f"{host}:{gone_pid}")
        if namespace is not None:
            trial.set_user_attr("worker_pid_namespace", namespace)
            trial.set_user_attr("worker_boot_id", boot)
        trial.set_user_attr("heartbeat", time.time())
        trials[what] = trial.number
    reaped = reap_dead_trials(study, grace=60.0, log=quiet)
    assert sorted(reaped) == sorted(trials[what] for what, (_, _, dead) in cases.items() if dead)


def test_ctrl_c_leaves_no_trial_running(tmp_path):

    # again, as a user would: one SIGINT was lost once under load (FACTS.md: numba's dispatcher can swallow one) when it
    # lands outside learn()'s deferral, while the model is built
    study, returncode = _signal_mid_trial(tmp_path, signal.SIGINT, attempts=3)
    assert returncode == 130
    states = [t.state for t in study.get_trials()]
    assert TrialState.RUNNING not in states and states == [TrialState.FAIL]


class CtrlCTurnedIntoAnErrorEnv(NaNRewardEnv):
    """An env whose construction meets a Ctrl-C inside code that turns it into another error, as Optuna's journal lock
    does when Ctrl-C lands while it waits (it releases a lock it never took: "did not possess lock")."""

    def __init__(self) -> None:
        try:
            signal.raise_signal(signal.SIGINT)
        except BaseException:
            raise RuntimeError("Error: did not possess lock") from None


@pytest.fixture
def interactive_sigint():
    """Python's own SIGINT handler for this test (a test run started in the background has SIGINT ignored)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_a_ctrl_c_that_library_code_turned_into_another_error_stops_the_sweep(tmp_path, interactive_sigint):
    """Not one failed trial and on to the next: the sweep stops as on Ctrl-C, leaving no trial RUNNING."""
    gym.register("CtrlCTurnedIntoAnErrorTestEnv-v0", entry_point=CtrlCTurnedIntoAnErrorEnv)
    try:
        settings = SweepSettings("qlearning", "CtrlCTurnedIntoAnErrorTestEnv-v0", n_trials=3, n_timesteps=500,
                                 output_dir=str(tmp_path))  # fmt: skip
        with pytest.raises(KeyboardInterrupt) as raised:
            run_sweep(settings, log=quiet)
    finally:
        gym.registry.pop("CtrlCTurnedIntoAnErrorTestEnv-v0")
    assert isinstance(raised.value.__cause__, RuntimeError)
    study = optuna.load_study(study_name=settings.name, storage=journal(tmp_path / "study.log"))
    assert [t.state for t in study.get_trials()] == [TrialState.FAIL]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the sweep's counting handler is gone


def test_deferred_interrupts_inside_counted_ones_are_counted_and_handlers_restored(interactive_sigint):
    from sb3_ertsq.core.interrupts import CountedInterrupts, DeferredInterrupt, interrupts_received

    before = interrupts_received()
    with CountedInterrupts() as counted:
        assert not counted.received
        with DeferredInterrupt() as deferred:
            signal.raise_signal(signal.SIGINT)  # recorded, not raised
            assert deferred.pending[0]
        assert counted.received and interrupts_received() == before + 1
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
    assert interrupts_received() == before + 2
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_journal_lock_released_by_force_meanwhile_releases_without_error(tmp_path):
    """A worker stopped holding the journal lock past Optuna's grace period has it released by another; when it
    resumes, its own release (its write was made) is no error: Optuna's lock raised "did not possess lock" there."""
    from sb3_ertsq.experiment.sweep.journal import journal_lock_class

    path = tmp_path / "study.log"
    stopped, other = journal_lock_class()(str(path)), journal_lock_class()(str(path))
    stopped.acquire()
    other.release()  # what Optuna's acquire() does once the lock file is older than its grace period
    assert other.acquire()  # the other worker takes the lock and writes
    other.release()
    stopped.release()  # the stopped worker resumes
    assert not Path(str(path) + ".lock").exists()


# ---------------------------------------------------------------------------------------------- torn journals
def _sweep_cli(tmp_path: Path, n_trials: int = 1) -> tuple[int, str]:
    args = ["--algo", "qlearning", "--env", "MazeEnv-v0", "--n-trials", str(n_trials), "--n-timesteps", "2000"]
    args += ["--n-evaluations", "1", "--output-dir", str(tmp_path), "--study-name", "s"]
    done = subprocess.run([sys.executable, "-m", "sb3_ertsq.cli", "sweep", *args], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    return done.returncode, done.stderr


def test_a_torn_journal_is_named_and_repaired_keeping_every_complete_record(tmp_path):
    """A study.log truncated mid-record (as a full disk leaves it) and then written to by another worker: every later
    worker exits 1 naming the file and line and the repair, without a traceback; ``--repair-storage`` keeps every
    complete record (the original copied aside), and the study goes on with its trials."""
    assert _sweep_cli(tmp_path, n_trials=2)[0] == 0
    log = tmp_path / "study.log"
    lines = log.read_bytes().splitlines(keepends=True)
    log.write_bytes(b"".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])  # the last write cut short
    _sweep_cli(tmp_path)  # another worker appends after the torn bytes (and fails)
    for _ in range(2):  # every later worker: the same clear error
        returncode, err = _sweep_cli(tmp_path)
        assert returncode == 1 and "Traceback" not in err, err[-2000:]
        assert re.search(r"study.log: line \d+ is a torn record .* sb3-ertsq sweep --repair-storage --storage", err), err
    damaged = log.read_bytes()
    assert main(["sweep", "--repair-storage", "--output-dir", str(tmp_path)]) == 0
    backups = list(tmp_path.glob("study.log.torn-*"))
    assert len(backups) == 1 and backups[0].read_bytes() == damaged
    repaired = log.read_bytes().splitlines()
    whole_lines = [line for line in damaged.splitlines() if _parses(line)]
    assert all(line in repaired for line in whole_lines)  # every complete line kept
    assert len(repaired) >= len(whole_lines)
    before = optuna.load_study(study_name="s", storage=journal(log)).get_trials()
    assert before[0].state == TrialState.COMPLETE  # trial 1's last record was the one cut short: it is lost
    assert _sweep_cli(tmp_path)[0] == 0
    after = optuna.load_study(study_name="s", storage=journal(log)).get_trials()
    complete = [t.number for t in after if t.state == TrialState.COMPLETE]
    assert len(complete) == 1 + sum(t.state == TrialState.COMPLETE for t in before)


def _parses(line: bytes) -> bool:
    import json

    try:
        return isinstance(json.loads(line), dict)
    except ValueError:
        return False


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.dictionaries(st.sampled_from(["a", "b", "c"]), st.integers() | st.text(max_size=5)), min_size=2, max_size=8),
    st.data(),
)
def test_a_repair_keeps_exactly_the_complete_records(tmp_path_factory, records, data):
    """Property: a journal of records, one of them cut at any byte and the rest appended after it, repairs to the
    records in order without the cut one; a journal whose last line is a write in progress is not torn."""
    from sb3_ertsq.experiment.sweep.journal import check_journal, torn_lines

    encoded = [(json_record(k, record)) for k, record in enumerate(records)]
    cut_at = data.draw(st.integers(0, len(encoded) - 2), label="record cut")
    cut = data.draw(st.integers(1, len(encoded[cut_at]) - 2), label="byte")
    path = tmp_path_factory.mktemp("journal") / "study.log"
    path.write_bytes(b"".join(encoded[:cut_at]) + encoded[cut_at][:cut] + b"".join(encoded[cut_at + 1 :]))
    kept, torn = torn_lines(path)
    assert kept == encoded[:cut_at] + encoded[cut_at + 1 :] and [t.number for t in torn] == [cut_at + 1]
    with pytest.raises(ExperimentError, match=f"line {cut_at + 1} is a torn record"):
        check_journal(path)
    path.write_bytes(b"".join(encoded[:-1]) + encoded[-1][: len(encoded[-1]) // 2])  # a write in progress at the end
    assert torn_lines(path) == (encoded[:-1], [])
    check_journal(path)


def json_record(op_code: int, record: dict) -> bytes:
    import json

    return json.dumps({"op_code": op_code % 10, **record}, separators=(",", ":")).encode() + b"\n"


# ---------------------------------------------------------------------------------------------- PostgreSQL
# .ci/run starts a real server (.ci/postgres.sh) and exports its URL; elsewhere these tests say why they skip.
POSTGRES = os.environ.get("SB3_ERTSQ_TEST_POSTGRES")
_skip_without_postgres = pytest.mark.skipif(
    POSTGRES is None, reason="no PostgreSQL server: set SB3_ERTSQ_TEST_POSTGRES (bash .ci/postgres.sh starts one)"
)


def needs_postgres(test: Any) -> Any:
    """Marks a test ``postgres`` (``pytest -m postgres`` selects it) and skips it, saying why, without a server."""
    return pytest.mark.postgres(_skip_without_postgres(test))


def test_the_postgres_marker_selects_the_postgresql_tests() -> None:
    """``pytest -m postgres`` selects exactly the tests that need the server (the marker's help names its variable)."""
    done = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-m", "postgres", "-p", "no:cacheprovider",
                           str(Path(__file__))], capture_output=True, text=True, cwd=ROOT, timeout=120)  # fmt: skip
    selected = [line for line in done.stdout.splitlines() if "::" in line]
    decorated = re.findall(r"^@needs_postgres$", Path(__file__).read_text(), re.M)
    assert len(selected) == len(decorated) >= 3, done.stdout[-2000:]
    markers = subprocess.run([sys.executable, "-m", "pytest", "--markers"], capture_output=True, text=True, cwd=ROOT)
    assert "@pytest.mark.postgres: needs a PostgreSQL server (SB3_ERTSQ_TEST_POSTGRES" in markers.stdout


def pg_trials(name: str) -> list:
    """The trials of a PostgreSQL study, through an engine disposed right after (no connection left open)."""
    storage = optuna.storages.RDBStorage(POSTGRES)
    try:
        return optuna.load_study(study_name=name, storage=storage).get_trials()
    finally:
        storage.engine.dispose()


@contextlib.contextmanager
def fresh_database() -> Any:
    """The URL of a new, empty PostgreSQL database on the test server, dropped afterwards (its role has CREATEDB)."""
    import sqlalchemy

    assert POSTGRES is not None
    server = sqlalchemy.create_engine(POSTGRES, isolation_level="AUTOCOMMIT", poolclass=sqlalchemy.pool.NullPool)
    name = f"sb3_ertsq_fresh_{uuid.uuid4().hex[:8]}"
    with server.connect() as connection:
        connection.execute(sqlalchemy.text(f"CREATE DATABASE {name}"))
    try:
        yield POSTGRES.rsplit("/", 1)[0] + "/" + name
    finally:
        with server.connect() as connection:
            connection.execute(sqlalchemy.text(f"DROP DATABASE {name} WITH (FORCE)"))
        server.dispose()


SCHEMA_RACE = """
import sys, warnings
warnings.simplefilter("ignore")
import optuna
optuna.logging.set_verbosity(optuna.logging.ERROR)
from sb3_ertsq.experiment.sweep import SweepSettings
from sb3_ertsq.experiment.sweep.storage import rdb_storage
storage = rdb_storage(sys.argv[1], SweepSettings(algo="qlearning", env="MazeEnv-v0"))
optuna.create_study(study_name="race", storage=storage, load_if_exists=True)
storage.engine.dispose()
print("ok")
"""


@needs_postgres
def test_workers_started_together_on_a_fresh_database_all_start():
    """Six workers creating Optuna's tables on one new database at the same moment (a cluster job array): the schema
    lock lets one create them and the others find them; none fails with UniqueViolation. A fresh database each run."""
    for _ in range(2):
        with fresh_database() as url:
            workers = [
                subprocess.Popen([sys.executable, "-c", SCHEMA_RACE, url], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                for _ in range(6)
            ]
            for worker in workers:
                out, err = worker.communicate(timeout=300)
                assert worker.returncode == 0 and out.strip() == b"ok", err.decode()[-2000:]


@needs_postgres
@pytest.mark.slow
def test_four_worker_processes_share_one_postgresql_study(tmp_path):
    """Four processes on one PostgreSQL study: the total budget is met (plus at most one per worker), trial numbers
    are unique, no lock errors, every trial finished COMPLETE."""
    name = f"pg-{uuid.uuid4().hex[:8]}"
    args = ["--algo", "qlearning", "--env", "MazeEnv-v0", "--n-trials", "3", "--max-total-trials", "8"]
    args += ["--n-timesteps", "3000", "--n-evaluations", "1", "--output-dir", str(tmp_path), "--study-name", name]
    args += ["--storage", POSTGRES]
    workers = [
        subprocess.Popen(
            [sys.executable, str(ROOT / "scripts" / "sweep.py"), *args],
            cwd=tmp_path,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        for _ in range(4)
    ]
    for worker in workers:
        _, err = worker.communicate(timeout=600)
        assert worker.returncode == 0, err.decode()[-3000:]
        assert b"locked" not in err and b"OperationalError" not in err
    trials = pg_trials(name)
    assert 8 <= len(trials) <= 8 + 4
    assert sorted(t.number for t in trials) == list(range(len(trials)))
    assert all(t.state == TrialState.COMPLETE for t in trials)


@needs_postgres
@pytest.mark.slow
def test_a_killed_workers_postgresql_trial_is_retried_by_optunas_heartbeat(tmp_path):
    """SIGKILL mid-trial: Optuna's heartbeat (1 s, grace 2 s) lets the next worker fail the stale trial, and the retry
    callback runs it again with the same parameters (and so, through its user attributes, the same seed)."""
    import time

    name = f"pg-{uuid.uuid4().hex[:8]}"
    common = ["--algo", "qlearning", "--env", "MazeEnv-v0", "--study-name", name, "--storage", POSTGRES]
    common += ["--heartbeat-interval", "1", "--grace-period", "2", "--output-dir", str(tmp_path)]
    long_run = [*common, "--n-trials", "1", "--n-timesteps", str(10**9), "--n-evaluations", "1000"]
    worker = subprocess.Popen(
        [sys.executable, "-c", RUN_SWEEP_SCRIPT, str(ROOT / "scripts" / "sweep.py"), *long_run],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        running: list = []
        while time.monotonic() < deadline and not running:
            time.sleep(0.5)
            try:
                running = [t for t in pg_trials(name) if t.state == TrialState.RUNNING]
            except KeyError:
                pass  # the study is not created yet
        assert running, "no trial started"
        time.sleep(1.5)  # a heartbeat or two in the database
        worker.send_signal(signal.SIGKILL)
        worker.wait(timeout=30)
    finally:
        worker.kill()
    time.sleep(3)  # past the grace period
    # --continue: a shorter budget than the killed worker's endless one
    assert main(["sweep", *common, "--n-trials", "1", "--n-timesteps", "2000", "--n-evaluations", "1", "--continue"]) == 0
    trials = pg_trials(name)
    assert trials[0].state == TrialState.FAIL
    retried = [t for t in trials[1:] if t.params == trials[0].params]
    assert retried and retried[0].state == TrialState.COMPLETE
    assert retried[0].user_attrs["seed"] == trials[0].user_attrs["seed"]
