"""An experiment's spec: the methods, envs, seeds, budgets and metrics of a YAML file, checked as it is read.

A spec (``experiments/*.yml``; docs/experiments.md has the full format)::

    name: paper
    seeds: {first: 0, count: 40}          # or a list of seeds
    tuning_seeds: []                      # seeds a sweep or a choice used: a report refuses their records
    envs:
      MountainCarEnv-v0: {episodes: 200, max_episode_steps: 2000, threshold: 600}   # the env's time limit
      CartPole-v1: {steps: 50000, evaluation_episodes: 10, settings: {bounds: [[...], [...]]}}
    methods:
      ertsq: {algo: ertsq}                               # the env's entry of sb3_ertsq/hyperparams/ertsq.yml
      erqlearning-time: {algo: erqlearning, overrides: {replacement: time}}
      ertsq-defaults: {algo: ertsq, hyperparams: defaults}   # the constructor's defaults
    reference: ertsq                      # the method every other one is compared with, seed by seed
    final_episodes: 20                    # k of "the mean of the last k episodes"

A *run* is one (method, env, seed); its settings are the method's source (the YAML entry or the defaults), then the
env's ``settings``, then the method's ``overrides``, then its ``env_overrides`` for that env.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import inspect
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from sb3_ertsq.core.validation import shown
from sb3_ertsq.experiment.baselines import RL_ZOO3_DQN
from sb3_ertsq.experiment.hyperparams import (
    EXTRA_KEYS,
    RESERVED,
    VARIANTS,
    default_hyperparams_file,
    load_hyperparams,
    read_yaml,
)
from sb3_ertsq.experiment.registry import ALGORITHMS, ExperimentError

# SB3's DQN with rl-zoo3's tuned settings (sb3_ertsq.experiment.baselines), run as a reference beside ours.
DQN = "dqn"
# where a method's settings come from: the env's entry of sb3_ertsq/hyperparams/<algo>.yml, of a variant's
# sb3_ertsq/hyperparams/<variant>/<algo>.yml, or the constructor's defaults
SOURCES = ("yaml", *(f"yaml/{variant}" for variant in VARIANTS), "defaults")
SPEC_KEYS = ("name", "description", "seeds", "tuning_seeds", "envs", "methods", "reference", "final_episodes")
ENV_KEYS = ("episodes", "steps", "max_episode_steps", "threshold", "evaluation_episodes", "settings")
METHOD_KEYS = ("algo", "hyperparams", "overrides", "env_overrides", "label")


def _mapping(value: Any, what: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ExperimentError(f"{what} must be a mapping, got {shown(value)}")
    return dict(value)


def _known(entry: Mapping[str, Any], allowed: Sequence[str], what: str) -> None:
    unknown = [key for key in entry if key not in allowed]
    if unknown:
        raise ExperimentError(f"{what}: unknown key {', '.join(map(repr, unknown))}; allowed: {', '.join(allowed)}")


def _positive_int(value: Any, what: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ExperimentError(f"{what} must be an integer >= {minimum}, got {shown(value)}")
    return value


def seed_list(value: Any, what: str) -> tuple[int, ...]:
    """Seeds as a list of distinct integers >= 0, or ``{first: F, count: N}`` for F, F + 1, ..., F + N - 1."""
    if isinstance(value, Mapping):
        _known(value, ("first", "count"), what)
        first = _positive_int(value.get("first", 0), f"{what}.first", minimum=0)
        count = _positive_int(value.get("count"), f"{what}.count")
        return tuple(range(first, first + count))
    if isinstance(value, list) and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value):
        if len(set(value)) != len(value):
            raise ExperimentError(f"{what}: a seed appears twice in {value}")
        return tuple(value)
    raise ExperimentError(f"{what} must be a list of integers >= 0 or {{first: F, count: N}}, got {shown(value)}")


@dataclass(frozen=True)
class EnvPlan:
    """One env of a spec: its budget (``episodes`` or ``steps``), the paper's threshold, the greedy evaluation."""

    env_id: str
    episodes: int | None = None
    steps: int | None = None
    max_episode_steps: int | None = None
    threshold: float | None = None
    evaluation_episodes: int = 0
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def total_timesteps(self) -> int:
        """What ``learn()`` is given: the step budget, or episodes x the episode cap (an episode budget stops
        learning after its last episode)."""
        if self.steps is not None:
            return self.steps
        assert self.episodes is not None and self.max_episode_steps is not None
        return self.episodes * self.max_episode_steps


@dataclass(frozen=True)
class MethodPlan:
    """One method: an algorithm (an ``--algo`` key or ``dqn``) and where its settings come from."""

    key: str
    algo: str
    hyperparams: str = "yaml"
    overrides: dict[str, Any] = field(default_factory=dict)
    env_overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    label: str = ""

    def settings(self, env: EnvPlan) -> dict[str, Any]:
        """The constructor keyword arguments of this method on ``env``, as written in YAML (schedules as mappings)."""
        base: dict[str, Any] = {}
        if self.hyperparams.startswith("yaml"):
            if self.algo == DQN and self.hyperparams != "yaml":
                raise ExperimentError(f"method {self.key!r}: dqn takes hyperparams yaml (rl-zoo3's settings) or defaults")
            if self.algo == DQN:
                if env.env_id not in RL_ZOO3_DQN:
                    raise ExperimentError(f"method {self.key!r}: rl-zoo3's DQN settings have no entry for {env.env_id}")
                base = copy.deepcopy(RL_ZOO3_DQN[env.env_id])
            else:
                variant = self.hyperparams.partition("/")[2] or None
                entry, notice = load_hyperparams(default_hyperparams_file(self.algo, variant), env.env_id)
                if notice is not None:
                    raise ExperimentError(f"method {self.key!r}: {notice}; set hyperparams: defaults to use them")
                base = {k: v for k, v in entry.items() if k not in EXTRA_KEYS}
        extra = {} if self.algo == DQN else env.settings
        return {**base, **copy.deepcopy(extra), **copy.deepcopy(self.overrides), **self.env_overrides.get(env.env_id, {})}


@functools.cache
def _signature_defaults(algo: str) -> dict[str, Any]:
    if algo == DQN:
        from stable_baselines3 import DQN as SB3DQN

        cls: type = SB3DQN
    else:
        cls = ALGORITHMS[algo]
    return {
        name: parameter.default
        for name, parameter in inspect.signature(cls).parameters.items()
        if name not in RESERVED and parameter.default is not inspect.Parameter.empty
    }


# Constructor arguments added after records were first written, with the value at which the code runs exactly as it
# did before them: at that value they are left out of a run's definition, so the records written before stay the
# runs they were (a changed default, by contrast, is another run).
NEUTRAL_ADDITIONS: dict[str, Any] = {"trace_decay": 0.0}


def constructor_arguments(algo: str, settings: Mapping[str, Any]) -> dict[str, Any]:
    """``algo``'s constructor defaults updated by ``settings``, JSON-ready (what JSON cannot hold, as its repr),
    without the :data:`NEUTRAL_ADDITIONS` at their neutral values."""
    arguments = {**_signature_defaults(algo), **settings}
    for name, neutral in NEUTRAL_ADDITIONS.items():
        if name in arguments and arguments[name] == neutral:
            del arguments[name]
    return json.loads(json.dumps(arguments, sort_keys=True, default=repr))


@dataclass(frozen=True)
class Run:
    """One (method, env, seed) of a spec, with everything a worker needs to run it and nothing else."""

    method: str
    algo: str
    env: EnvPlan
    seed: int
    settings: dict[str, Any]

    @property
    def run_id(self) -> str:
        return f"{self.env.env_id}/{self.method}/{self.seed}"

    def definition(self) -> dict[str, Any]:
        """What makes the run's result: a record made from another definition is not this run's."""
        env = self.env
        return {
            "algo": self.algo,
            "env": env.env_id,
            "seed": self.seed,
            # every constructor argument, the settings over the constructor's defaults: a changed default is
            # another run, and a setting given that equals the default is the same run
            "arguments": constructor_arguments(self.algo, self.settings),
            "budget": {"episodes": env.episodes, "steps": env.steps, "max_episode_steps": env.max_episode_steps},
            "evaluation_episodes": env.evaluation_episodes,
        }

    def definition_hash(self) -> str:
        return hash_definition(self.definition())


def hash_definition(definition: Mapping[str, Any]) -> str:
    """The hash a record keeps of its run's definition (JSON with sorted keys, SHA-256, 16 hex digits)."""
    text = json.dumps(definition, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class ExperimentSpec:
    """A parsed, checked spec (:func:`load_spec`)."""

    name: str
    seeds: tuple[int, ...]
    envs: dict[str, EnvPlan]
    methods: dict[str, MethodPlan]
    tuning_seeds: tuple[int, ...] = ()
    reference: str | None = None
    final_episodes: int = 20
    description: str = ""
    text: str = ""

    def runs(self) -> list[Run]:
        """Every run of the spec, the longest first (so that a pool of workers ends together)."""
        out = [
            Run(method.key, method.algo, env, seed, method.settings(env))
            for env in self.envs.values()
            for method in self.methods.values()
            for seed in self.seeds
        ]
        return sorted(out, key=lambda run: -run.env.total_timesteps)

    def narrowed(
        self, methods: Sequence[str] | None = None, envs: Sequence[str] | None = None, n_seeds: int | None = None
    ) -> ExperimentSpec:
        """This spec with only ``methods``, ``envs`` and its first ``n_seeds`` seeds (the CLI's ``--methods``,
        ``--envs``, ``--seeds``)."""
        for asked, known, what in ((methods, self.methods, "method"), (envs, self.envs, "env")):
            unknown = [name for name in asked or () if name not in known]
            if unknown:
                raise ExperimentError(
                    f"spec {self.name!r} has no {what} {', '.join(map(repr, unknown))}; it has: {', '.join(known)}"
                )
        if n_seeds is not None and not 1 <= n_seeds <= len(self.seeds):
            raise ExperimentError(f"--seeds must be between 1 and the spec's {len(self.seeds)} seeds, got {n_seeds}")
        return ExperimentSpec(
            self.name,
            self.seeds[:n_seeds] if n_seeds is not None else self.seeds,
            {k: v for k, v in self.envs.items() if envs is None or k in envs},
            {k: v for k, v in self.methods.items() if methods is None or k in methods},
            self.tuning_seeds,
            self.reference,
            self.final_episodes,
            self.description,
            self.text,
        )


def _env_plan(env_id: str, entry: Any) -> EnvPlan:
    what = f"envs.{env_id}"
    entry = _mapping(entry, what)
    _known(entry, ENV_KEYS, what)
    limit = _registered_max_steps(env_id)
    episodes, steps = entry.get("episodes"), entry.get("steps")
    if (episodes is None) == (steps is None):
        raise ExperimentError(f"{what}: give the budget as exactly one of episodes: E or steps: N")
    max_steps = entry.get("max_episode_steps")
    if episodes is not None:
        _positive_int(episodes, f"{what}.episodes")
        if limit is None:
            raise ExperimentError(f"{what}: an episode budget needs an env with a time limit (gymnasium's max_episode_steps)")
        if max_steps is not None and max_steps != limit:
            raise ExperimentError(
                f"{what}.max_episode_steps is {shown(max_steps)}, but the env's time limit is {limit}: an episode "
                "budget runs the registered env, so give its limit or leave max_episode_steps out"
            )
        max_steps = limit
    else:
        _positive_int(steps, f"{what}.steps")
    threshold = entry.get("threshold")
    if threshold is not None:
        if episodes is None:
            raise ExperimentError(f"{what}: a threshold (episodes to an episode length) needs an episode budget")
        if isinstance(threshold, bool) or not isinstance(threshold, int | float) or threshold <= 0:
            raise ExperimentError(f"{what}.threshold must be a number > 0, got {shown(threshold)}")
    evaluation = _positive_int(entry.get("evaluation_episodes", 0), f"{what}.evaluation_episodes", minimum=0)
    settings = _mapping(entry.get("settings"), f"{what}.settings")
    return EnvPlan(env_id, episodes, steps, max_steps, None if threshold is None else float(threshold), evaluation, settings)


def _registered_max_steps(env_id: str) -> int | None:
    """The registered env's time limit (None: none); an id gymnasium does not know is an error."""
    import gymnasium as gym

    import sb3_ertsq.envs  # noqa: F401  (registers the built-in envs)

    try:
        limit = gym.spec(env_id).max_episode_steps
    except gym.error.Error as error:
        raise ExperimentError(f"envs.{env_id}: unknown env id ({error})") from None
    return None if limit is None else int(limit)


def _method_plan(key: str, entry: Any, envs: Mapping[str, EnvPlan]) -> MethodPlan:
    what = f"methods.{key}"
    entry = _mapping(entry, what)
    _known(entry, METHOD_KEYS, what)
    algo = entry.get("algo")
    if algo not in (*ALGORITHMS, DQN):
        raise ExperimentError(f"{what}.algo must be one of {', '.join((*ALGORITHMS, DQN))}, got {shown(algo)}")
    source = entry.get("hyperparams", "yaml")
    if source not in SOURCES:
        raise ExperimentError(f"{what}.hyperparams must be one of {', '.join(SOURCES)}, got {shown(source)}")
    env_overrides = _mapping(entry.get("env_overrides"), f"{what}.env_overrides")
    for env_id in env_overrides:
        if env_id not in envs:
            raise ExperimentError(f"{what}.env_overrides names {env_id!r}, which is not among the spec's envs")
        env_overrides[env_id] = _mapping(env_overrides[env_id], f"{what}.env_overrides.{env_id}")
    return MethodPlan(
        key,
        algo,
        source,
        _mapping(entry.get("overrides"), f"{what}.overrides"),
        env_overrides,
        str(entry.get("label", "")),
    )


def parse_spec(text: str, what: str = "the spec") -> ExperimentSpec:
    """The spec in the YAML ``text``; a mistake raises :class:`~sb3_ertsq.experiment.ExperimentError` naming it."""
    content = read_yaml(text, what)
    if not isinstance(content, Mapping):
        raise ExperimentError(f"{what} must be a mapping with keys {', '.join(SPEC_KEYS)}, got {shown(content)}")
    _known(content, SPEC_KEYS, what)
    name = content.get("name")
    if not isinstance(name, str) or not name:
        raise ExperimentError(f"{what}: name must be a non-empty string, got {shown(name)}")
    envs_entry = _mapping(content.get("envs"), "envs")
    methods_entry = _mapping(content.get("methods"), "methods")
    if not envs_entry or not methods_entry:
        raise ExperimentError(f"{what}: give at least one env (envs:) and one method (methods:)")
    envs = {str(env_id): _env_plan(str(env_id), entry) for env_id, entry in envs_entry.items()}
    methods = {str(key): _method_plan(str(key), entry, envs) for key, entry in methods_entry.items()}
    seeds = seed_list(content.get("seeds"), "seeds")
    tuning = seed_list(content["tuning_seeds"], "tuning_seeds") if content.get("tuning_seeds") else ()
    reference = content.get("reference")
    if reference is not None and reference not in methods:
        raise ExperimentError(f"{what}: reference {reference!r} is not one of the methods ({', '.join(methods)})")
    final = _positive_int(content.get("final_episodes", 20), "final_episodes")
    spec = ExperimentSpec(name, seeds, envs, methods, tuning, reference, final, str(content.get("description", "")), text)
    for method in methods.values():  # a missing YAML entry is found now, not in a worker
        for env in envs.values():
            method.settings(env)
    return spec


def load_spec(path: str | Path) -> ExperimentSpec:
    """The spec of the YAML file at ``path`` (:func:`parse_spec`)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise ExperimentError(f"cannot read the spec {path}: {error.strerror or error}") from None
    return parse_spec(text, str(path))


def dump_yaml(value: Any) -> str:
    return yaml.safe_dump(value, sort_keys=False)
