"""Shared fixtures: the algorithm classes every SB3-contract test runs over."""

from __future__ import annotations

import gymnasium
import pytest

import sb3_ertsq

# Importing rl-zoo3 (tests/test_zoo.py does) replaces gymnasium's TimeLimit with its PatchedTimeLimit for the whole
# process (rl_zoo3/gym_patches.py). Every other test sees gymnasium as a user without rl-zoo3 has it.
TIME_LIMIT_SLOTS = ((gymnasium.wrappers, "TimeLimit"), (gymnasium.wrappers.common, "TimeLimit"))
TIME_LIMIT_SLOTS += ((gymnasium.envs.registration, "TimeLimit"),)


def gymnasium_time_limit() -> type:
    """gymnasium's own TimeLimit, whether or not rl-zoo3 has patched it (its patch subclasses gymnasium's)."""
    cls = gymnasium.wrappers.common.TimeLimit
    while cls.__module__.startswith("rl_zoo3"):
        cls = cls.__mro__[1]
    return cls


def _set_time_limit(monkeypatch: pytest.MonkeyPatch, cls: type) -> None:
    for module, name in TIME_LIMIT_SLOTS:
        if hasattr(module, name):
            monkeypatch.setattr(module, name, cls)


@pytest.fixture(autouse=True)
def gymnasium_unpatched(monkeypatch: pytest.MonkeyPatch) -> None:
    _set_time_limit(monkeypatch, gymnasium_time_limit())


@pytest.fixture
def rl_zoo3_time_limit(gymnasium_unpatched: None, monkeypatch: pytest.MonkeyPatch) -> None:
    """gymnasium as it is inside rl-zoo3's scripts: its PatchedTimeLimit in place of TimeLimit (tests/test_zoo.py)."""
    from rl_zoo3.gym_patches import PatchedTimeLimit

    _set_time_limit(monkeypatch, PatchedTimeLimit)


# Every algorithm, by name: a class that goes missing fails the tests instead of dropping out of them.
ALGORITHM_NAMES = ["QLearning", "ERQLearning", "DynaQ", "TreeDynaQ", "ERTSQ", "PrioritizedERTSQ"]


@pytest.fixture(params=ALGORITHM_NAMES)
def algo(request: pytest.FixtureRequest) -> type:
    """Each algorithm class the package exports."""
    return getattr(sb3_ertsq, request.param)
