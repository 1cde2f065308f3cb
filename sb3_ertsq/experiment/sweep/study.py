"""A sweep's study and its objective (rl-zoo3's ``-optimize``): ``sb3-ertsq sweep`` and ``scripts/sweep.py``.

One study, any number of worker processes: each runs ``--n-trials`` trials of the same study in the same storage.
The default storage is a journal file in the output folder (no server; Optuna's ``JournalStorage``), as is any
``--storage`` path ending in ``.log`` (rl-zoo3's convention); an Optuna URL (``postgresql://...``) spreads the
study over machines. docs/sweeps.md says how, and what the objective is:

- the built-in envs: the paper's figure of merit as an area: minus the mean length of the episodes of the run
  (the area under the learning curve per episode; shorter is better), reported after each evaluation interval;
- any other env: the mean return of ``--n-eval-episodes`` greedy episodes on an env seeded apart from training,
  reported at each of ``--n-evaluations`` points (so pruning works for both).

Each trial's seed comes from the study seed and the trial number (``trial.user_attrs["seed"]``), so a trial can be
rerun exactly; with ``--seeds-per-trial K`` a trial learns from K consecutive seeds (``trial.user_attrs["seeds"]``,
their scores in ``"seed_values"``) and its value is their mean, pruned on the first seed's reports. A trial that
raises (a NaN reward, a bad combination of settings) ends FAIL with the reason in ``trial.user_attrs["fail_reason"]``
and the sweep goes on.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_ertsq.callbacks.periods import NEVER
from sb3_ertsq.core.interrupts import CountedInterrupts, interrupts_received
from sb3_ertsq.experiment.registry import ALGORITHMS, ExperimentError
from sb3_ertsq.experiment.sweep.journal import check_journal
from sb3_ertsq.experiment.sweep.results import write_results
from sb3_ertsq.experiment.sweep.samplers import constructor_arguments, sample_params
from sb3_ertsq.experiment.sweep.settings import SweepSettings
from sb3_ertsq.experiment.sweep.storage import Heartbeat, journal_path, rdb_storage, reap_dead_trials, resolve_storage


def trial_seed(study_seed: int, trial_number: int) -> int:
    """A trial's seed: from the study seed and the trial number, so that a trial can be rerun exactly."""
    return (study_seed * 1_000_003 + trial_number) % 2**31


def trial_seeds(study_seed: int, trial_number: int, seeds_per_trial: int = 1) -> list[int]:
    """The seeds of a trial that learns from ``seeds_per_trial`` of them: consecutive, trial k's after trial k - 1's
    (study seed 0, 3 per trial: trial 0 learns from 0, 1, 2, trial 1 from 3, 4, 5); one per trial is
    :func:`trial_seed`."""
    first = trial_seed(study_seed, trial_number * seeds_per_trial)
    return [(first + j) % 2**31 for j in range(seeds_per_trial)]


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
class TrialTakenError(Exception):
    """This worker's trial was failed and queued again by another worker while this one was silent past the grace
    period (stopped, suspended): its result would not count, so it is dropped (see :class:`Objective`)."""


def trial_taken(trial: Any) -> bool:
    """Whether ``trial`` (this worker's) is no longer RUNNING in the storage: another worker reaped it."""
    from optuna.trial import TrialState

    return bool(trial.study._storage.get_trial(trial._trial_id).state != TrialState.RUNNING)


class _Report(BaseCallback):
    """Every ``interval`` steps: score the run so far, report it to the trial, stop learning if it is pruned or if
    another worker has taken the trial over."""

    def __init__(self, trial: Any, interval: int, score: Callable[[], float]) -> None:
        super().__init__()
        self.trial, self.interval, self.score = trial, interval, score
        self.next_at, self.step, self.pruned, self.taken, self.last = interval, 0, False, False, -math.inf

    def _on_step(self) -> bool:
        if self.num_timesteps < self.next_at:
            return True
        self.next_at += self.interval
        if trial_taken(self.trial):
            self.taken = True
            return False
        self.last = self.score()
        self.trial.report(self.last, self.step)
        self.step += 1
        if self.trial.should_prune():
            self.pruned = True
            return False
        return True

    def calls_until_due(self) -> int:
        # the first call at which num_timesteps reaches next_at (sb3_ertsq.callbacks.periods)
        model = self.model
        return max(1, math.ceil((self.next_at - model.num_timesteps) / model.n_envs))

    def needs_episode_ends(self) -> bool:
        return False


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

    def calls_until_due(self) -> int:
        return NEVER  # only episode ends matter (sb3_ertsq.callbacks.periods)


# A greedy policy on an env without a time limit may never end an episode (CliffWalking-v1's, walking into a wall):
# its evaluation episodes are cut here, so that the trial ends with a poor score instead of hanging the sweep.
EVALUATION_STEP_LIMIT = 10_000


def evaluation_env(settings: SweepSettings) -> gym.Env:
    """The env that scores a trial: ``gym.make(env, **env_kwargs)``, cut at :data:`EVALUATION_STEP_LIMIT` steps per
    episode when it has no time limit of its own."""
    env = settings.make_env()
    if env.spec is None or env.spec.max_episode_steps is None:
        env = gym.wrappers.TimeLimit(env, EVALUATION_STEP_LIMIT)
    return env


def trial_value(settings: SweepSettings, params: dict[str, Any], seed: int, trial: Any = None) -> float:
    """Learn with ``params`` from ``seed`` and score the run as the sweep does (reporting to ``trial`` if given)."""
    import optuna

    env = settings.make_env() if settings.env_kwargs else settings.env
    model = ALGORITHMS[settings.algo](env, seed=seed, **constructor_arguments(settings.fixed, params))
    lengths = _Lengths()

    def score() -> float:
        if settings.paper_metric:
            # minus the area under the learning curve per episode; a run that ended no episode scores its budget
            return -float(np.mean(lengths.lengths)) if lengths.lengths else -float(settings.n_timesteps)
        eval_env = Monitor(evaluation_env(settings))
        eval_env.reset(seed=seed + 1_000_000)
        returns, _ = evaluate_policy(
            model, eval_env, n_eval_episodes=settings.n_eval_episodes, deterministic=True, return_episode_rewards=True
        )
        eval_env.close()
        return float(np.mean(returns))

    callbacks: list[BaseCallback] = [lengths]
    report = None
    if trial is not None:
        report = _Report(trial, max(settings.n_timesteps // settings.n_evaluations, 1), score)
        callbacks.append(report)
    with model:
        model.learn(settings.n_timesteps, callback=callbacks, log_interval=None)
        if report is not None and report.taken:
            raise TrialTakenError(f"trial {trial.number} was taken over by another worker")
        if report is not None and report.pruned:
            raise optuna.TrialPruned(f"pruned at evaluation {report.step} with {report.last:g}")
        return score()


class Objective:
    """The objective of a sweep's trials; it counts the trials it started and those another worker took over."""

    def __init__(self, settings: SweepSettings, heartbeat: Heartbeat | None = None) -> None:
        self.settings, self.heartbeat = settings, heartbeat
        self.started, self.taken = 0, 0

    def __call__(self, trial: Any) -> float:
        settings, heartbeat = self.settings, self.heartbeat
        self.started += 1
        interrupts = interrupts_received()
        try:
            if heartbeat is not None:
                heartbeat.add(trial)
            # a retried trial keeps the seed of the trial it repeats, so it can finish what that one would have
            seed = trial.user_attrs.get("seed")
            if seed is None:
                seed = trial_seeds(settings.seed, trial.number, settings.seeds_per_trial)[0]
                trial.set_user_attr("seed", seed)
            params = sample_params(trial, settings.algo, settings.search)
            if settings.seeds_per_trial == 1:
                value = trial_value(settings, params, seed, trial)
            else:
                seeds = [(seed + j) % 2**31 for j in range(settings.seeds_per_trial)]
                trial.set_user_attr("seeds", seeds)
                # the first seed reports (and may be pruned); the others learn to the end, and the trial's value is
                # the mean of every seed's score, so that one lucky seed does not pick the entry
                values = [trial_value(settings, params, seeds[0], trial)]
                values += [trial_value(settings, params, other) for other in seeds[1:]]
                trial.set_user_attr("seed_values", values)
                value = float(np.mean(values))
            if trial_taken(trial):  # taken over after its last report
                raise TrialTakenError(f"trial {trial.number} was taken over by another worker")
        except Exception as error:
            if interrupts_received() != interrupts:
                # a Ctrl-C that library code turned into another error (core/interrupts.py): the sweep stops
                raise KeyboardInterrupt from error
            # (the storage's own errors included: a worker resumed past the grace period finds its journal lock
            # released by another, "did not possess lock")
            if isinstance(error, TrialTakenError) or trial_taken(trial):
                import optuna

                self.taken += 1
                # a TrialPruned to Optuna: it logs one line (no traceback) and refuses to record it; optimize() goes on
                raise optuna.TrialPruned(f"trial {trial.number} was taken over by another worker") from None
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


def objective(settings: SweepSettings, heartbeat: Heartbeat | None = None) -> Objective:
    """The objective of the trials of ``settings`` (an :class:`Objective`)."""
    return Objective(settings, heartbeat)


def optimize(study: Any, run: Objective, n_trials: int, n_jobs: int, callbacks: list[Any]) -> None:
    """``study.optimize`` for ``n_trials`` trials that this worker finishes: a trial another worker took over while
    this one was paused past the grace period (Optuna then refuses to record it: "Cannot tell a FAIL trial") is
    dropped with a warning, and the worker goes on with its next trial."""
    while True:
        remaining = n_trials - (run.started - run.taken)
        if remaining <= 0:
            return
        taken_before = run.taken
        try:
            study.optimize(run, n_trials=remaining, n_jobs=n_jobs, callbacks=callbacks, catch=(Exception,))
            return
        except ValueError as error:
            if run.taken == taken_before or not str(error).startswith("Cannot tell"):
                raise
        warnings.warn(
            f"a trial of this worker was taken over by another worker while this one was silent past the grace period "
            f"(stopped or suspended); its result is dropped (the retry counts) and this worker goes on with "
            f"{n_trials - (run.started - run.taken)} more trial(s)",
            RuntimeWarning,
            stacklevel=2,
        )
        if any(isinstance(callback, _StopAtTotal) and callback.reached(study) for callback in callbacks):
            return


class _StopAtTotal:
    """Stop this worker once the study has ``total`` finished trials (reaped ones excluded: their retry counts)."""

    def __init__(self, total: int) -> None:
        self.total = total

    def __call__(self, study: Any, trial: Any) -> None:
        if self.reached(study):
            study.stop()

    def reached(self, study: Any) -> bool:
        return finished_trials(study) >= self.total


def finished_trials(study: Any) -> int:
    from optuna.trial import TrialState

    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL))
    return sum(1 for trial in done if not trial.user_attrs.get("reaped"))


# ---------------------------------------------------------------------------------------------- the sweep
STUDY_SETTINGS_ATTR = "sb3_ertsq_study_settings"
# the command-line flag of each study setting, for messages
SETTING_FLAGS = {
    **{name: "--" + name.replace("_", "-") for name in ("algo", "env", "n_timesteps", "n_evaluations", "n_eval_episodes")},
    **{"seed": "--seed", "params": "-p", "search": "--search (and the algorithm's own sampler)", "env_kwargs": "--env-kwargs"},
}


class StudySettingsError(ExperimentError):
    """A study resumed with other study settings than its trials ran with (a usage error: the flags disagree)."""


def check_study_settings(study: Any, settings: SweepSettings, log: Callable[[str], None]) -> None:
    """Record what the study's trials measure (:meth:`SweepSettings.study_settings`) when it has no record yet; refuse
    to go on with a study recorded with other settings, naming each that differs, unless ``continue_study``: its
    trials would mix two budgets or search spaces, and its best trial would mean neither."""
    ours = settings.study_settings()
    recorded = study.user_attrs.get(STUDY_SETTINGS_ATTR)
    if recorded is None:
        study.set_user_attr(STUDY_SETTINGS_ATTR, ours)
        return
    differ = [
        f"{SETTING_FLAGS.get(name, name)} {json_text(recorded.get(name))} (now {json_text(ours.get(name))})"
        for name in sorted(set(recorded) | set(ours))
        if recorded.get(name) != ours.get(name)
    ]
    if not differ:
        return
    said = f"the study {settings.name} ran its trials with {'; '.join(differ)}"
    if not settings.continue_study:
        raise StudySettingsError(
            f"{said}: pass --continue to add trials with the new settings to it anyway, or --study-name for a new study"
        )
    log(f"{said}; going on with the new settings (--continue)")


def json_text(value: Any) -> str:
    return json.dumps(value, sort_keys=True)


def run_sweep(settings: SweepSettings, pruner: Any = None, log: Callable[[str], None] = print) -> Any:
    """Run this worker's trials of the study (created or resumed), then write the study's results; returns it."""
    import optuna

    output = Path(settings.output_dir)
    output.mkdir(parents=True, exist_ok=True)
    storage = resolve_storage(settings.storage, output, settings.n_jobs)
    journal = isinstance(storage, optuna.storages.JournalStorage)
    if journal:
        try:
            return _run_sweep(settings, storage, output, pruner, log)
        except ValueError:
            # Optuna's JSONDecodeError (or "Invalid log format") when another worker tore the journal meanwhile:
            # said by file and line, with the repair
            check_journal(journal_path(settings.storage, output))
            raise
    return _run_sweep(settings, storage, output, pruner, log)


def _run_sweep(settings: SweepSettings, storage: Any, output: Path, pruner: Any, log: Callable[[str], None]) -> Any:
    import optuna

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
    check_study_settings(study, settings, log)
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
        with CountedInterrupts() as interrupts:
            try:
                optimize(study, objective(settings, heartbeat), settings.n_trials, settings.n_jobs, callbacks)
            except Exception as error:
                if interrupts.received:  # a Ctrl-C turned into another error between trials (core/interrupts.py)
                    raise KeyboardInterrupt from error
                raise
    finally:
        if heartbeat is not None:
            heartbeat.stop()
        write_results(study, settings)
        if not journal:
            storage.engine.dispose()  # close this process's pooled connections to the server
    where = settings.storage if settings.storage and "://" in settings.storage else str(output / "study.log")
    log(f"results in {output}/; watch the study with: optuna-dashboard {where}")
    return study
