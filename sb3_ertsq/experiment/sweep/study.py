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
rerun exactly; a trial that raises (a NaN reward, a bad combination of settings) ends FAIL with the reason in
``trial.user_attrs["fail_reason"]`` and the sweep goes on.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_ertsq.experiment.registry import ALGORITHMS
from sb3_ertsq.experiment.sweep.results import write_results
from sb3_ertsq.experiment.sweep.samplers import sample_params
from sb3_ertsq.experiment.sweep.settings import SweepSettings
from sb3_ertsq.experiment.sweep.storage import Heartbeat, rdb_storage, reap_dead_trials, resolve_storage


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
