"""Shared fixtures: the algorithm classes every SB3-contract test runs over."""

from __future__ import annotations

import pytest

import sb3_ertsq

ALGORITHM_NAMES = [name for name in ("QLearning", "ERQLearning", "DynaQ", "TreeDynaQ", "ERTSQ") if hasattr(sb3_ertsq, name)]


@pytest.fixture(params=ALGORITHM_NAMES)
def algo(request: pytest.FixtureRequest) -> type:
    """Each algorithm class the package exports."""
    return getattr(sb3_ertsq, request.param)
