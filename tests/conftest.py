"""Shared fixtures: the algorithm classes every SB3-contract test runs over."""

from __future__ import annotations

import pytest

import sb3_ertsq

# Every algorithm, by name: a class that goes missing fails the tests instead of dropping out of them.
ALGORITHM_NAMES = ["QLearning", "ERQLearning", "DynaQ", "TreeDynaQ", "ERTSQ", "PrioritizedERTSQ"]


@pytest.fixture(params=ALGORITHM_NAMES)
def algo(request: pytest.FixtureRequest) -> type:
    """Each algorithm class the package exports."""
    return getattr(sb3_ertsq, request.param)
