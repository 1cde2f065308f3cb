"""The Q representation an algorithm is given by name: ``policy_kwargs={"representation": ..., "representation_kwargs": ...}``.

- ``"grid"`` (the default): one Q-value per cell of discrete(·), the paper's tables (no ``representation_kwargs``);
- ``"tile_coding"``: :class:`~sb3_ertsq.representation.tile_coding.TileCoding` over the grid's bounds, with
  ``representation_kwargs`` ``tilings`` (k, default 8), ``tiles`` (intervals per dimension of one tiling; default the
  grid's ``bins``) and ``size`` (hash into this many rows; default None, exact);
- ``"tree_partition"``: Q per leaf of the tree model (``sb3_ertsq.planning.tree_partition``), for the tree methods,
  which build it (no ``representation_kwargs``: the tree's ``max_leaves`` sizes it).

The grid itself stays: the models (the Dyna table, ΔQ and the plan counts of eq. 13, the experience table's cells)
are indexed by its cells whatever represents Q.
"""

from __future__ import annotations

from typing import Any

from sb3_ertsq.representation.base import Representation
from sb3_ertsq.representation.tile_coding import TileCoding
from sb3_ertsq.representation.uniform_grid import UniformGrid

REPRESENTATIONS = ("grid", "tile_coding", "tree_partition")
TILE_CODING_KWARGS = ("tilings", "tiles", "size")
DEFAULT_TILINGS = 8


def make_representation(name: str, kwargs: dict[str, Any] | None, grid: UniformGrid) -> Representation:
    """The Q representation ``name`` with ``kwargs`` over ``grid``'s box; errors name what is wrong and what is allowed."""
    kwargs = {} if kwargs is None else kwargs
    if not isinstance(kwargs, dict):
        raise TypeError(f"representation_kwargs must be a dict or None, got {kwargs!r}")
    if name == "grid":
        if kwargs:
            raise ValueError(f"the grid representation takes no representation_kwargs (its cells are bins=), got {kwargs}")
        return grid
    if name == "tile_coding":
        unknown = sorted(set(kwargs) - set(TILE_CODING_KWARGS))
        if unknown:
            raise ValueError(f"unknown tile coding arguments {unknown}; allowed: {list(TILE_CODING_KWARGS)}")
        return TileCoding(
            tilings=kwargs.get("tilings", DEFAULT_TILINGS),
            tiles=kwargs.get("tiles", grid.bins),
            low=grid.low,
            high=grid.high,
            size=kwargs.get("size"),
        )
    if name == "tree_partition":
        raise ValueError("the tree partition is built by the tree methods (ERTSQ, TreeDynaQ, PrioritizedERTSQ)")
    raise ValueError(f"unknown representation {name!r}; allowed: {list(REPRESENTATIONS)}")


POLICY_KWARGS = ("representation", "representation_kwargs")


def check_policy_kwargs(policy_kwargs: Any, algorithm: str, supported: tuple[str, ...] = REPRESENTATIONS) -> None:
    """``policy_kwargs`` of a tabular algorithm: None, or a dict of ``POLICY_KWARGS`` (module docstring) naming a
    representation among the algorithm's ``supported`` ones."""
    if policy_kwargs is None:
        return
    if not isinstance(policy_kwargs, dict):
        raise TypeError(f"policy_kwargs must be a dict or None, got {policy_kwargs!r}")
    unknown = sorted(set(policy_kwargs) - set(POLICY_KWARGS))
    if unknown:
        raise ValueError(f"TabularPolicy takes the policy_kwargs {list(POLICY_KWARGS)}, got unknown {unknown}")
    name = policy_kwargs.get("representation", "grid")
    if name not in REPRESENTATIONS:
        raise ValueError(f"unknown representation {name!r}; allowed: {list(REPRESENTATIONS)}")
    if name not in supported:
        raise ValueError(f"{algorithm} learns with the representations {list(supported)}, not {name!r}")
