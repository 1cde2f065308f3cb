"""Hyperparameter sweeps with Optuna, in rl-zoo3's terms (``-optimize``): ``sb3-ertsq sweep`` and ``scripts/sweep.py``.

One study, any number of worker processes: each runs ``--n-trials`` trials of the same study in the same storage.
The default storage is a journal file in the output folder (no server; Optuna's ``JournalStorage``), as is any
``--storage`` path ending in ``.log`` (rl-zoo3's convention); an Optuna URL (``postgresql://...``) spreads the
study over machines. docs/sweeps.md says how, and what the objective is:

- the built-in envs: the paper's figure of merit as an area: minus the mean length of the episodes of the run
  (the area under the learning curve per episode; shorter is better), reported after each evaluation interval;
- any other env: the mean return of ``--n-eval-episodes`` greedy episodes on an env seeded apart from training,
  reported at each of ``--n-evaluations`` points (so pruning works for both).

Each trial's seed comes from the study seed and the trial number (``trial.user_attrs["seed"]``), so a trial can be
rerun exactly; a trial that raises (a NaN reward, a bad combination of settings) ends FAIL with the reason in
``trial.user_attrs["fail_reason"]`` and the sweep goes on.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import socket
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_ertsq.experiment.registry import ALGORITHMS, PAPER_THRESHOLDS, ExperimentError

SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "halving", "none")


# ---------------------------------------------------------------------------------------------- search spaces
def sample_table_params(trial: Any) -> dict[str, Any]:
    """What every algorithm shares: β, γ, ε (the paper's Tables I and III lie inside: β 0.7/0.9, γ 0.8/0.85, ε 0.05/0.3)."""
    return {
        "learning_rate": trial.suggest_float("learning_rate", 0.05, 1.0, log=True),
        "gamma": trial.suggest_categorical("gamma", [0.8, 0.85, 0.9, 0.95, 0.99, 0.995]),
        "exploration_rate": trial.suggest_float("exploration_rate", 0.01, 0.3, log=True),
    }


def sample_qlearning_params(trial: Any) -> dict[str, Any]:
    return sample_table_params(trial)


def _planning(trial: Any) -> dict[str, Any]:
    # the tables' N: 5 (mountain car), 15 (maze)
    return {"planning_steps": trial.suggest_categorical("planning_steps", [1, 2, 5, 10, 15])}


def sample_erqlearning_params(trial: Any) -> dict[str, Any]:
    return {
        **sample_table_params(trial),
        **_planning(trial),
        "buffer_size": trial.suggest_categorical("buffer_size", [1_000, 10_000, 100_000]),
        "replacement": trial.suggest_categorical("replacement", ["time", "reward"]),
    }


def sample_dynaq_params(trial: Any) -> dict[str, Any]:
    return {**sample_table_params(trial), **_planning(trial)}


def sample_treedynaq_params(trial: Any) -> dict[str, Any]:
    # σ²_sth in squared fractions of the range: Table I's 2.0e-5 and Table III's 8.3e-5 (converted) inside
    return {
        **sample_table_params(trial),
        **_planning(trial),
        "sample_threshold": trial.suggest_categorical("sample_threshold", [5, 10, 15, 20]),
        "state_variance_threshold": trial.suggest_float("state_variance_threshold", 1e-6, 1e-3, log=True),
        "reward_variance_threshold": trial.suggest_float("reward_variance_threshold", 1e-3, 100.0, log=True),
        "terminal_variance_threshold": trial.suggest_categorical("terminal_variance_threshold", [None, 0.01]),
    }


def sample_ertsq_params(trial: Any) -> dict[str, Any]:
    # λ over [0, 0.95]: eq. 13's stated [0, 0.5) and Table III's 0.9
    return {
        **sample_treedynaq_params(trial),
        "exploration_weight": trial.suggest_float("exploration_weight", 0.0, 0.95),
        "delta_q_scale": trial.suggest_categorical("delta_q_scale", ["absolute", "relative"]),
    }


def sample_prioritizedertsq_params(trial: Any) -> dict[str, Any]:
    # θ log-uniform over [1e-6, 1]: from Sutton & Barto's "small" to a whole reward unit
    return {
        **sample_ertsq_params(trial),
        "priority_threshold": trial.suggest_float("priority_threshold", 1e-6, 1.0, log=True),
        "predecessors_per_cell": trial.suggest_categorical("predecessors_per_cell", [2, 4, 8, 16]),
    }


SAMPLE_PARAMS: dict[str, Callable[[Any], dict[str, Any]]] = {
    "qlearning": sample_qlearning_params,
    "erqlearning": sample_erqlearning_params,
    "dynaq": sample_dynaq_params,
    "treedynaq": sample_treedynaq_params,
    "ertsq": sample_ertsq_params,
    "prioritizedertsq": sample_prioritizedertsq_params,
}


class _Names:
    """A stand-in trial that records the names a sampler suggests (each suggestion returns its first choice)."""

    def __init__(self) -> None:
        self.names: list[str] = []

    def _suggest(self, name: str, low: Any, *args: Any, **kwargs: Any) -> Any:
        self.names.append(name)
        return low

    suggest_float = suggest_int = _suggest

    def suggest_categorical(self, name: str, choices: Any) -> Any:
        self.names.append(name)
        return choices[0]


def sampled_names(algo: str) -> list[str]:
    """The names of the hyperparameters ``sample_<algo>_params`` searches."""
    names = _Names()
    SAMPLE_PARAMS[algo](names)
    return names.names


def sample_params(trial: Any, algo: str, search: dict[str, list[Any]] | None = None) -> dict[str, Any]:
    """``sample_<algo>_params(trial)`` plus one categorical choice per entry of ``search`` (``--search``)."""
    params = SAMPLE_PARAMS[algo](trial)
    for name, choices in (search or {}).items():
        params[name] = trial.suggest_categorical(name, choices)
    return params


# ---------------------------------------------------------------------------------------------- settings
@dataclass
class SweepSettings:
    """One worker's sweep (rl-zoo3's flag names)."""

    algo: str
    env: str
    n_trials: int = 10
    max_total_trials: int | None = None
    n_jobs: int = 1
    study_name: str | None = None
    storage: str | None = None
    n_timesteps: int = 50_000
    n_evaluations: int = 5
    n_eval_episodes: int = 5
    sampler: str = "tpe"
    pruner: str = "median"
    n_startup_trials: int = 5
    seed: int = 0
    output_dir: str = "sweeps"
    fixed: dict[str, Any] | None = None  # constructor arguments every trial gets (e.g. bins, bounds)
    search: dict[str, list[Any]] | None = None  # more categorical parameters to search (e.g. bins: [6, 10, 20])
    heartbeat_interval: float = 10.0  # seconds between a running trial's signs of life
    grace_period: float | None = None  # a RUNNING trial silent this long is dead (default: 3 heartbeats)

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ExperimentError(f"unknown algorithm {self.algo!r}; choose from {', '.join(ALGORITHMS)}")
        for name, low in (("n_trials", 1), ("n_jobs", 1), ("n_timesteps", 1), ("n_evaluations", 1), ("n_eval_episodes", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ExperimentError(f"{name} must be an int >= {low}, got {value!r}")
        if self.sampler not in SAMPLERS:
            raise ExperimentError(f"sampler must be one of {', '.join(SAMPLERS)}, got {self.sampler!r}")
        if self.pruner not in PRUNERS:
            raise ExperimentError(f"pruner must be one of {', '.join(PRUNERS)}, got {self.pruner!r}")
        if not (self.heartbeat_interval > 0):
            raise ExperimentError(f"heartbeat_interval must be > 0 seconds, got {self.heartbeat_interval!r}")
        self._check_search()

    def _check_search(self) -> None:
        searched = sampled_names(self.algo)
        for name, choices in (self.search or {}).items():
            if name in searched:
                raise ExperimentError(
                    f"--search {name}: sample_{self.algo}_params searches {name} already; --search adds parameters it "
                    f"does not search ({', '.join(searched)} are searched), or fix it for every trial with -p {name}=..."
                )
            if name in (self.fixed or {}):
                raise ExperimentError(f"--search {name}: -p {name}=... fixes it for every trial; give one of the two")
            plain = (type(None), bool, int, float, str)
            if not isinstance(choices, list) or not choices or not all(isinstance(c, plain) for c in choices):
                raise ExperimentError(
                    f"--search {name}: expected a non-empty list of numbers, strings, booleans or null (Optuna's "
                    f"categorical choices), got {choices!r}"
                )

    @property
    def grace(self) -> float:
        return self.grace_period if self.grace_period is not None else 3.0 * self.heartbeat_interval

    @property
    def name(self) -> str:
        return self.study_name or f"{self.algo}_{self.env}"

    @property
    def paper_metric(self) -> bool:
        """Whether trials are scored by the paper's metric (the built-in envs) or by the evaluation return."""
        return self.env in PAPER_THRESHOLDS


def resolve_storage(storage: str | None, output_dir: Path, n_jobs: int, workers_hint: int = 1) -> Any:
    """The Optuna storage: a journal file by default or for a ``.log`` path, else the URL as given.

    SQLite is warned about when more than one worker may write: it locks the whole file per write, and concurrent
    workers fail with "database is locked" (use the journal file or PostgreSQL).
    """
    import optuna
    from optuna.storages.journal import JournalFileBackend

    if storage is None or storage.endswith(".log"):
        path = output_dir / "study.log" if storage is None else Path(storage)
        path.parent.mkdir(parents=True, exist_ok=True)
        return optuna.storages.JournalStorage(JournalFileBackend(str(path)))
    if "://" not in storage:
        raise ExperimentError(f"--storage must be a path ending in .log or an Optuna URL (postgresql://...), got {storage!r}")
    if storage.startswith("sqlite") and max(n_jobs, workers_hint) > 1:
        warnings.warn(
            "SQLite storage with more than one worker: SQLite locks the whole file on every write, so concurrent workers "
            "fail with 'database is locked'; use a journal file (--storage study.log) or PostgreSQL",
            UserWarning,
            stacklevel=2,
        )
    return storage


def rdb_storage(url: str, settings: SweepSettings) -> Any:
    """An RDB storage (PostgreSQL, ...) with Optuna's own heartbeat: a trial whose worker stops beating for the grace
    period is failed and retried with the same parameters by whichever worker notices (Optuna >= 4.9 names the
    callback RetryHeartbeatStaleTrialCallback; older ones RetryFailedTrialCallback)."""
    import optuna

    storages = optuna.storages
    with warnings.catch_warnings():
        # Optuna marks the heartbeat as experimental; it is what its docs recommend for many workers
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if hasattr(storages, "RetryHeartbeatStaleTrialCallback"):
            callback = storages.RetryHeartbeatStaleTrialCallback(max_retry=3)
            retry: dict[str, Any] = {"heartbeat_stale_trial_callback": callback}
        else:
            retry = {"failed_trial_callback": storages.RetryFailedTrialCallback(max_retry=3)}
        return storages.RDBStorage(
            url,
            # one engine per process (Optuna's); pre-ping replaces connections the server dropped
            engine_kwargs={"pool_pre_ping": True},
            heartbeat_interval=max(int(settings.heartbeat_interval), 1),
            grace_period=max(int(settings.grace), 2),
            **retry,
        )


def trial_seed(study_seed: int, trial_number: int) -> int:
    """A trial's seed: from the study seed and the trial number, so that a trial can be rerun exactly."""
    return (study_seed * 1_000_003 + trial_number) % 2**31


def _sampler(settings: SweepSettings) -> Any:
    import optuna

    # workers of one study must not draw the same start-up points: each process seeds its sampler apart
    seed = (settings.seed * 7919 + os.getpid()) % 2**31
    if settings.sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed, n_startup_trials=settings.n_startup_trials, multivariate=False)


def _pruner(settings: SweepSettings) -> Any:
    import optuna

    if settings.pruner == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=settings.n_startup_trials, n_warmup_steps=1)
    if settings.pruner == "halving":
        return optuna.pruners.SuccessiveHalvingPruner()
    return optuna.pruners.NopPruner()


# ---------------------------------------------------------------------------------------------- the objective
class _Report(BaseCallback):
    """Every ``interval`` steps: score the run so far, report it to the trial, stop learning if it is pruned."""

    def __init__(self, trial: Any, interval: int, score: Callable[[], float]) -> None:
        super().__init__()
        self.trial, self.interval, self.score = trial, interval, score
        self.next_at, self.step, self.pruned, self.last = interval, 0, False, -math.inf

    def _on_step(self) -> bool:
        if self.num_timesteps < self.next_at:
            return True
        self.next_at += self.interval
        self.last = self.score()
        self.trial.report(self.last, self.step)
        self.step += 1
        if self.trial.should_prune():
            self.pruned = True
            return False
        return True


class _Lengths(BaseCallback):
    """The length of every episode the run ends (the paper's learning curve)."""

    def __init__(self) -> None:
        super().__init__()
        self.lengths: list[int] = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            episode = info.get("episode")
            if episode is not None:
                self.lengths.append(int(episode["l"]))
        return True


def trial_value(settings: SweepSettings, params: dict[str, Any], seed: int, trial: Any = None) -> float:
    """Learn with ``params`` from ``seed`` and score the run as the sweep does (reporting to ``trial`` if given)."""
    import optuna

    model = ALGORITHMS[settings.algo](settings.env, seed=seed, **{**(settings.fixed or {}), **params})
    lengths = _Lengths()

    def score() -> float:
        if settings.paper_metric:
            # minus the area under the learning curve per episode; a run that ended no episode scores its budget
            return -float(np.mean(lengths.lengths)) if lengths.lengths else -float(settings.n_timesteps)
        env = Monitor(gym.make(settings.env))
        env.reset(seed=seed + 1_000_000)
        returns, _ = evaluate_policy(
            model, env, n_eval_episodes=settings.n_eval_episodes, deterministic=True, return_episode_rewards=True
        )
        env.close()
        return float(np.mean(returns))

    callbacks: list[BaseCallback] = [lengths]
    report = None
    if trial is not None:
        report = _Report(trial, max(settings.n_timesteps // settings.n_evaluations, 1), score)
        callbacks.append(report)
    with model:
        model.learn(settings.n_timesteps, callback=callbacks, log_interval=None)
        if report is not None and report.pruned:
            raise optuna.TrialPruned(f"pruned at evaluation {report.step} with {report.last:g}")
        return score()


def objective(settings: SweepSettings, heartbeat: Heartbeat | None = None) -> Callable[[Any], float]:
    def run(trial: Any) -> float:
        # a retried trial keeps the seed of the trial it repeats, so it can finish what that one would have
        seed = trial.user_attrs.get("seed")
        if seed is None:
            seed = trial_seed(settings.seed, trial.number)
            trial.set_user_attr("seed", seed)
        if heartbeat is not None:
            heartbeat.add(trial)
        params = sample_params(trial, settings.algo, settings.search)
        try:
            value = trial_value(settings, params, seed, trial)
        except Exception as error:
            if type(error).__name__ == "TrialPruned":
                raise
            trial.set_user_attr("fail_reason", f"{type(error).__name__}: {error}")
            raise
        finally:
            if heartbeat is not None:
                heartbeat.remove(trial)
        if not math.isfinite(value):
            trial.set_user_attr("fail_reason", f"the objective is not finite ({value})")
            raise ValueError(f"trial {trial.number}: the objective is not finite ({value})")
        return value

    return run


# ---------------------------------------------------------------------------------------------- liveness (journal)
WORKER = f"{socket.gethostname()}:{os.getpid()}"


class Heartbeat:
    """Writes ``heartbeat`` (a time) on the trials this process runs, every ``interval`` seconds, from a thread.

    Optuna's journal storage has no heartbeat of its own: a worker killed mid-trial leaves its trial RUNNING for
    ever. :func:`reap_dead_trials` fails such trials (and queues them again) once their heartbeat is older than the
    grace period, or at once when their worker was a process of this machine that no longer exists.
    """

    def __init__(self, study: Any, interval: float) -> None:
        self.study, self.interval = study, interval
        self.running: set[int] = set()
        self.lock = threading.Lock()
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._beat, name="sb3_ertsq-sweep-heartbeat", daemon=True)
        self.thread.start()

    def add(self, trial: Any) -> None:
        trial.set_user_attr("worker", WORKER)
        trial.set_user_attr("heartbeat", time.time())
        with self.lock:
            self.running.add(trial._trial_id)

    def remove(self, trial: Any) -> None:
        with self.lock:
            self.running.discard(trial._trial_id)

    def _beat(self) -> None:
        while not self.stopped.wait(self.interval):
            with self.lock:
                ids = list(self.running)
            for trial_id in ids:
                with contextlib.suppress(Exception):  # a trial that just finished cannot take attributes
                    self.study._storage.set_trial_user_attr(trial_id, "heartbeat", time.time())

    def stop(self) -> None:
        self.stopped.set()
        self.thread.join(timeout=5.0)


def _worker_gone(worker: str) -> bool:
    host, _, pid = worker.rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def reap_dead_trials(study: Any, grace: float, log: Callable[[str], None] = print) -> list[int]:
    """Fail the RUNNING trials whose worker is dead, and queue each again with its parameters and seed."""
    from optuna.trial import TrialState

    reaped = []
    now = time.time()
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        worker = trial.user_attrs.get("worker")
        beat = trial.user_attrs.get("heartbeat", trial.datetime_start.timestamp() if trial.datetime_start else now)
        dead = (worker is not None and worker != WORKER and _worker_gone(worker)) or now - beat > grace
        if not dead:
            continue
        reason = f"its worker {worker} died (no heartbeat for {now - beat:.0f} s)"
        study._storage.set_trial_user_attr(trial._trial_id, "fail_reason", reason)
        study._storage.set_trial_user_attr(trial._trial_id, "reaped", True)
        if not study._storage.set_trial_state_values(trial._trial_id, TrialState.FAIL):
            continue  # another worker reaped it first
        study.enqueue_trial(trial.params, user_attrs={"retry_of": trial.number, "seed": trial.user_attrs.get("seed")})
        reaped.append(trial.number)
        log(f"trial {trial.number}: {reason}; failed and queued again with the same parameters")
    return reaped


class _StopAtTotal:
    """Stop this worker once the study has ``total`` finished trials (reaped ones excluded: their retry counts)."""

    def __init__(self, total: int) -> None:
        self.total = total

    def __call__(self, study: Any, trial: Any) -> None:
        if finished_trials(study) >= self.total:
            study.stop()


def finished_trials(study: Any) -> int:
    from optuna.trial import TrialState

    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL))
    return sum(1 for trial in done if not trial.user_attrs.get("reaped"))


# ---------------------------------------------------------------------------------------------- the sweep
def run_sweep(settings: SweepSettings, pruner: Any = None, log: Callable[[str], None] = print) -> Any:
    """Run this worker's trials of the study (created or resumed), then write the study's results; returns it."""
    import optuna

    output = Path(settings.output_dir)
    output.mkdir(parents=True, exist_ok=True)
    storage = resolve_storage(settings.storage, output, settings.n_jobs)
    journal = isinstance(storage, optuna.storages.JournalStorage)
    if not journal:
        storage = rdb_storage(storage, settings)
    study = optuna.create_study(
        study_name=settings.name,
        storage=storage,
        direction="maximize",
        sampler=_sampler(settings),
        pruner=pruner if pruner is not None else _pruner(settings),
        load_if_exists=True,
    )
    if journal:
        reap_dead_trials(study, settings.grace, log)
    callbacks: list[Any] = []
    if settings.max_total_trials is not None:
        # finished trials only: a dead worker's RUNNING trial does not count against the budget, nor its reaped FAIL
        callbacks.append(_StopAtTotal(settings.max_total_trials))
        finished = finished_trials(study)
        if finished >= settings.max_total_trials:
            limit = settings.max_total_trials
            log(f"the study {settings.name} has {finished} finished trials already (--max-total-trials {limit})")
            write_results(study, settings)
            if not journal:
                storage.engine.dispose()
            return study
    if journal:
        # other workers may die while this one runs: look before every trial
        callbacks.append(lambda study, trial: reap_dead_trials(study, settings.grace, log))
    heartbeat = Heartbeat(study, settings.heartbeat_interval) if journal else None
    try:
        study.optimize(
            objective(settings, heartbeat),
            n_trials=settings.n_trials,
            n_jobs=settings.n_jobs,
            callbacks=callbacks,
            catch=(Exception,),
        )
    finally:
        if heartbeat is not None:
            heartbeat.stop()
        write_results(study, settings)
        if not journal:
            storage.engine.dispose()  # close this process's pooled connections to the server
    where = settings.storage if settings.storage and "://" in settings.storage else str(output / "study.log")
    log(f"results in {output}/; watch the study with: optuna-dashboard {where}")
    return study


def write_results(study: Any, settings: SweepSettings) -> None:
    """``trials.csv`` (every trial: number, state, value, seed, params, fail reason) and, once a trial completed,
    ``<algo>.yml``: the best trial as an rl-zoo3-style entry that ``sb3-ertsq train --hyperparams`` takes."""
    from optuna.trial import TrialState

    output = Path(settings.output_dir)
    trials = study.get_trials(deepcopy=False)
    names = sorted({name for trial in trials for name in trial.params})
    with open(output / "trials.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["number", "state", "value", "seed", *names, "fail_reason"])
        for trial in trials:
            writer.writerow(
                [trial.number, trial.state.name, trial.value, trial.user_attrs.get("seed")]
                + [trial.params.get(name) for name in names]
                + [trial.user_attrs.get("fail_reason", "")]
            )
    completed = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not completed:
        return
    if len(completed) >= 2:
        write_plots(study, output)
    best = study.best_trial
    # rl-zoo3's layout: the policy first (python -m sb3_ertsq.zoo reads the file as it is)
    entry = {"policy": "TabularPolicy", **(settings.fixed or {}), **best.params, "n_timesteps": settings.n_timesteps}
    metric = "minus the mean episode length" if settings.paper_metric else "the mean greedy return"
    header = (
        f"# Best of study {settings.name}: trial {best.number}, value {best.value:.6g}, seed {best.user_attrs.get('seed')}\n"
        f"# (sb3-ertsq sweep; objective: {metric})\n"
    )
    (output / f"{settings.algo}.yml").write_text(header + dump_entry(settings.env, entry))


def write_plots(study: Any, output: Path) -> None:
    """``history.png`` (the value of every trial and the best so far) and ``importance.png`` (PED-ANOVA, named
    explicitly: Optuna 4 defaults to fANOVA, which needs scikit-learn, and Optuna 5 to PED-ANOVA, so naming it makes
    every supported version compute the same importances)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.visualization import matplotlib as optuna_plots

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna_plots.plot_optimization_history(study)
        plt.savefig(output / "history.png", dpi=100, bbox_inches="tight")
        plt.close("all")
        # with few trials PED-ANOVA says its quantiles coincide (equal importances): the plot says as much
        warnings.simplefilter("ignore", UserWarning)
        try:
            optuna_plots.plot_param_importances(study, evaluator=optuna.importance.PedAnovaImportanceEvaluator())
        except (ValueError, RuntimeError):
            plt.close("all")
            return  # too few distinct trials for importances
        plt.savefig(output / "importance.png", dpi=100, bbox_inches="tight")
        plt.close("all")


class _EntryDumper(yaml.SafeDumper):
    """rl-zoo3's layout: block mappings, lists on one line (``bounds: [[-2.4, ...], [2.4, ...]]``)."""


_EntryDumper.add_representer(
    list, lambda dumper, data: dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True)
)


def dump_entry(env_id: str, entry: dict[str, Any]) -> str:
    """``entry`` as the YAML entry of ``env_id`` in an rl-zoo3-style hyperparameter file."""
    return yaml.dump({env_id: _plain(entry)}, Dumper=_EntryDumper, sort_keys=False, default_flow_style=False)


def _plain(value: Any) -> Any:
    """Tuples and numpy scalars as YAML's plain lists and numbers."""
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
