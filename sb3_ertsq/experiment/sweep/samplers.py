"""One sampler per algorithm, ``sample_<algo>_params(trial) -> dict``, as rl-zoo3's ``hyperparams_opt.py`` has:
the search space of a sweep (rates log-uniform; the grid of discrete(·) searched with ``--search bins=[...]``).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any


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


class _Searched:
    """A trial whose suggestions of the names in ``search`` are categorical over ``search``'s choices instead: the
    sampler's own range of such a parameter is replaced (``--search gamma=[0.99,1.0]``)."""

    def __init__(self, trial: Any, search: dict[str, list[Any]]) -> None:
        self.trial, self.search = trial, search

    def _suggest(self, kind: str, name: str, *args: Any, **kwargs: Any) -> Any:
        if name in self.search:
            return self.trial.suggest_categorical(name, self.search[name])
        return getattr(self.trial, kind)(name, *args, **kwargs)

    def suggest_float(self, name: str, *args: Any, **kwargs: Any) -> Any:
        return self._suggest("suggest_float", name, *args, **kwargs)

    def suggest_int(self, name: str, *args: Any, **kwargs: Any) -> Any:
        return self._suggest("suggest_int", name, *args, **kwargs)

    def suggest_categorical(self, name: str, choices: Any) -> Any:
        return self._suggest("suggest_categorical", name, choices)


def sample_params(trial: Any, algo: str, search: dict[str, list[Any]] | None = None) -> dict[str, Any]:
    """``sample_<algo>_params(trial)`` with one categorical choice per entry of ``search`` (``--search``): a name the
    sampler searches gets ``search``'s choices in place of its own range; any other is added. A dotted name
    (``policy_kwargs.representation_kwargs.tilings``) is a value inside a dict argument (:func:`constructor_arguments`)."""
    search = search or {}
    params = SAMPLE_PARAMS[algo](_Searched(trial, search))
    for name, choices in search.items():
        if name not in params:
            params[name] = trial.suggest_categorical(name, choices)
    return params


def constructor_arguments(fixed: dict[str, Any] | None, params: dict[str, Any]) -> dict[str, Any]:
    """The constructor arguments of a trial: the ``fixed`` ones with the trial's ``params`` over them, a dotted name
    ``a.b.c`` setting ``c`` in the dict ``b`` in the dict argument ``a`` (made where the fixed ones have none)."""
    arguments = copy.deepcopy(fixed or {})
    for name, value in params.items():
        *path, leaf = name.split(".")
        target = arguments
        for key in path:
            inner = target.get(key)
            if inner is None:
                inner = target[key] = {}
            elif not isinstance(inner, dict):
                raise ValueError(f"{name}: {key} is {inner!r}, not a dict of arguments")
            target = inner
        target[leaf] = value
    return arguments
