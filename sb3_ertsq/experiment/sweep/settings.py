"""One worker's sweep, in rl-zoo3's flag names (``sb3-ertsq sweep --help``)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from sb3_ertsq.experiment.registry import ALGORITHMS, PAPER_THRESHOLDS, ExperimentError
from sb3_ertsq.experiment.sweep.samplers import sampled_names

SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "halving", "none")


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
    seeds_per_trial: int = 1  # seeds each trial learns from; its value is the mean of their scores
    sampler: str = "tpe"
    pruner: str = "median"
    n_startup_trials: int = 5
    seed: int = 0
    output_dir: str = "sweeps"
    fixed: dict[str, Any] | None = None  # constructor arguments every trial gets (e.g. bins, bounds)
    search: dict[str, list[Any]] | None = None  # more categorical parameters to search (e.g. bins: [6, 10, 20])
    env_kwargs: dict[str, Any] | None = None  # keyword arguments of gym.make (e.g. max_episode_steps, is_slippery)
    heartbeat_interval: float = 10.0  # seconds between a running trial's signs of life
    grace_period: float | None = None  # a RUNNING trial silent this long is dead (default: 3 heartbeats)
    continue_study: bool = False  # go on with a study whose trials were run with other study settings (--continue)

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ExperimentError(f"unknown algorithm {self.algo!r}; choose from {', '.join(ALGORITHMS)}")
        for name, low in (
            ("n_trials", 1),
            ("n_jobs", 1),
            ("n_timesteps", 1),
            ("n_evaluations", 1),
            ("n_eval_episodes", 1),
            ("seeds_per_trial", 1),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ExperimentError(f"{name} must be an int >= {low}, got {value!r}")
        if self.sampler not in SAMPLERS:
            raise ExperimentError(f"sampler must be one of {', '.join(SAMPLERS)}, got {self.sampler!r}")
        if self.pruner not in PRUNERS:
            raise ExperimentError(f"pruner must be one of {', '.join(PRUNERS)}, got {self.pruner!r}")
        if not (self.heartbeat_interval > 0):
            raise ExperimentError(f"heartbeat_interval must be > 0 seconds, got {self.heartbeat_interval!r}")
        if self.env_kwargs is not None and not isinstance(self.env_kwargs, dict):
            raise ExperimentError(f"env_kwargs must be a mapping of gym.make keyword arguments, got {self.env_kwargs!r}")
        self._check_search()

    def _check_search(self) -> None:
        # a name the sampler searches too gets these choices in place of its own range (samplers.sample_params)
        for name, choices in (self.search or {}).items():
            if name in (self.fixed or {}):
                raise ExperimentError(f"--search {name}: -p {name}=... fixes it for every trial; give one of the two")
            if "." in name and not all(name.split(".")):
                raise ExperimentError(f"--search {name}: a dotted name is argument.key[.key...], without empty parts")
            plain = (type(None), bool, int, float, str)
            if not isinstance(choices, list) or not choices or not all(isinstance(c, plain) for c in choices):
                raise ExperimentError(
                    f"--search {name}: expected a non-empty list of numbers, strings, booleans or null (Optuna's "
                    f"categorical choices), got {choices!r}"
                )

    def make_env(self) -> Any:
        """``gym.make(env, **env_kwargs)``."""
        import gymnasium as gym

        return gym.make(self.env, **(self.env_kwargs or {}))

    def study_settings(self) -> dict[str, Any]:
        """What a trial's value measures, as the study records it (JSON): the algorithm, the env, the budget and
        evaluation, the seed, the fixed parameters and the search space. Two runs of one study must agree on all of
        them (the sampler, the pruner, the number of trials and workers may change between runs)."""
        settings = {
            "algo": self.algo,
            "env": self.env,
            "n_timesteps": self.n_timesteps,
            "n_evaluations": self.n_evaluations,
            "n_eval_episodes": self.n_eval_episodes,
            "seed": self.seed,
            "params": self.fixed or {},
            "search": {"sampled": sampled_names(self.algo), **(self.search or {})},
        }
        if self.env_kwargs:  # (only when given: a study of an earlier version, without it, resumes as it was)
            settings["env_kwargs"] = self.env_kwargs
        if self.seeds_per_trial != 1:  # (likewise)
            settings["seeds_per_trial"] = self.seeds_per_trial
        return json.loads(json.dumps(settings))  # as the storage gives it back (tuples as lists)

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
