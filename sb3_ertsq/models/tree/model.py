"""The tree model of section 3.2: a regression tree over the continuous state space that predicts, per leaf and
action, the mean state variation Δi (eq. 4-5, 14, 17) and the mean reward (eq. 5, 15).

All state lives in seven preallocated numpy arrays (their layout: :mod:`sb3_ertsq.models.tree.layout`), so the model
is saved bit-exactly as plain arrays, shared between processes, and updated from compiled code: every operation is an
``@numba.njit`` function of :mod:`sb3_ertsq.models.tree.kernels`, and :class:`TreeModel` only builds, validates
(:mod:`sb3_ertsq.models.tree.invariants`) and inspects the arrays.
See docs/tree-model.md for the split procedure and docs/paper-notes.md for the choices the paper leaves open.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_ertsq.core.validation import check_choice, check_int, check_real, check_vector
from sb3_ertsq.models.component import ModelComponent
from sb3_ertsq.models.tree.invariants import CHECK_MESSAGES, tree_check
from sb3_ertsq.models.tree.kernels import TreeArrays, tree_lookup, tree_predict
from sb3_ertsq.models.tree.layout import (
    ARRAY_NAMES,
    BOX_LOW,
    C_DIM,
    C_RANGE,
    C_SCORE,
    C_VALID,
    C_VALUE,
    COUNT,
    DEPTH,
    LEFT,
    MAX_DEPTH,
    META_SIZE,
    N_CANDIDATE_COLUMNS,
    N_INSERTS,
    N_LEAVES,
    N_NODES,
    N_PARAMS_FIXED,
    N_SPLIT,
    N_TH,
    PARENT,
    PLAN_COUNT,
    PLAN_COUNT_A,
    RING_POS,
    RING_SIZE,
    S_ACTION,
    S_LEAF,
    S_STATE,
    SPLIT_DIM,
    SPLIT_RULE,
    SPLIT_RULES,
    SUM_DELTA,
    box_high_col,
    evictions_col,
    head_col,
    s_delta_col,
    s_reward_col,
    s_terminal_col,
    sum_delta_sq_col,
    sum_reward_col,
    sum_reward_sq_col,
    sum_terminal_col,
)
from sb3_ertsq.models.tree.split import tree_insert, tree_split_candidates, tree_split_key


@dataclass(frozen=True)
class Leaf:
    """One leaf of the tree: its box and, per action, the statistics of its stored samples.

    Per-action arrays have shape (A,) or (A, d); means are in the state's units, variances in units of
    ``delta_scale`` squared (the units of σ²_sth); entries of actions without samples are NaN.
    """

    node: int
    depth: int
    low: np.ndarray
    high: np.ndarray
    counts: np.ndarray
    mean_delta: np.ndarray
    var_delta: np.ndarray
    mean_reward: np.ndarray
    var_reward: np.ndarray
    terminal_rate: np.ndarray
    plan_count: int
    plan_counts: np.ndarray


class TreeModel(ModelComponent):
    """The tree model of section 3.2 (Algorithm 3) over preallocated arrays; see the module docstring for the layout.

    :param n_dims: dimensions d of the continuous state
    :param n_actions: number of discrete actions
    :param low: lower bounds of the state space, shape (d,), finite (the root's box)
    :param high: upper bounds, shape (d,), finite and > low; states outside [low, high] are clipped into it
    :param delta_scale: per-dimension scale of Δi (the Q-grid's cell widths), shape (d,) or a scalar, > 0;
        variances are measured in these units, predictions are returned in the state's units
    :param sample_threshold: N_th of condition 1 (a split needs N_a > N_th)
    :param state_variance_threshold: σ²_sth of condition 2, in units of ``delta_scale`` squared
    :param reward_variance_threshold: σ²_rth of condition 3
    :param terminal_variance_threshold: σ²_tth of our condition 4 (split where the terminal flag's variance
        p(1 - p) exceeds it), in [0, 0.25); inf (the default) turns it off, as in the paper
    :param split_rule: ``"aom"`` (eq. 7), ``"mor"`` (eq. 19) or ``"uss"`` (eq. 20)
    :param memory: capacity of the FIFO ring of stored samples
    :param max_leaves: the tree stops splitting at this many leaves
    """

    ARRAY_NAMES = ARRAY_NAMES
    struct_class = TreeArrays
    description = "tree"

    def __init__(
        self,
        n_dims: int,
        n_actions: int,
        low: Sequence[float] | np.ndarray,
        high: Sequence[float] | np.ndarray,
        delta_scale: float | Sequence[float] | np.ndarray,
        sample_threshold: int,
        state_variance_threshold: float,
        reward_variance_threshold: float,
        split_rule: str = "aom",
        memory: int = 50_000,
        max_leaves: int = 4096,
        terminal_variance_threshold: float = math.inf,
    ) -> None:
        self.n_dims = check_int("n_dims", n_dims, 1)
        self.n_actions = check_int("n_actions", n_actions, 1)
        self.low = check_vector("low", low, self.n_dims)
        self.high = check_vector("high", high, self.n_dims)
        for d in range(self.n_dims):
            if not (self.high[d] > self.low[d] and np.isfinite(self.high[d] - self.low[d])):
                raise ValueError(f"dimension {d}: high ({self.high[d]}) must be greater than low ({self.low[d]})")
        self.delta_scale = check_vector("delta_scale", delta_scale, self.n_dims, broadcast=True)
        if np.any(self.delta_scale <= 0.0):
            raise ValueError(f"delta_scale must be > 0 in every dimension, got {self.delta_scale.tolist()}")
        self.sample_threshold = check_int("sample_threshold", sample_threshold, 0)
        # inf disables a condition
        self.state_variance_threshold = check_real("state_variance_threshold", state_variance_threshold, 0.0, np.inf)
        self.reward_variance_threshold = check_real("reward_variance_threshold", reward_variance_threshold, 0.0, np.inf)
        self.terminal_variance_threshold = check_real("terminal_variance_threshold", terminal_variance_threshold, 0.0, np.inf)
        self.split_rule = check_choice("split_rule", split_rule, tuple(SPLIT_RULES))
        self.memory = check_int("memory", memory, 1)
        self.max_leaves = check_int("max_leaves", max_leaves, 1)
        self._allocate()

    def _allocate(self) -> None:
        d, a, p = self.n_dims, self.n_actions, 2 * self.max_leaves - 1
        self.node_int = np.zeros((p, PLAN_COUNT_A + 3 * a), dtype=np.int64)
        self.node_int[:, : SPLIT_DIM + 1] = -1
        self.node_int[:, head_col(a) : evictions_col(a)] = -1
        self.node_float = np.zeros((p, box_high_col(d) + d), dtype=np.float64)
        self.leaf_stats = np.zeros((p, a, sum_terminal_col(d) + 1), dtype=np.float64)
        self.sample_int = np.full((self.memory, 4), -1, dtype=np.int64)
        self.sample_float = np.zeros((self.memory, s_terminal_col(d) + 1), dtype=np.float64)
        self.meta = np.zeros(META_SIZE, dtype=np.int64)
        self.params = self._expected_params()
        # the root covers the whole state space
        self.node_int[0, PARENT] = -1
        self.node_float[0, BOX_LOW : box_high_col(d)] = self.low
        self.node_float[0, box_high_col(d) :] = self.high
        self.meta[N_NODES] = 1
        self.meta[N_LEAVES] = 1
        self.meta[SPLIT_RULE] = SPLIT_RULES[self.split_rule]

    @classmethod
    def array_bytes(cls, **config: Any) -> int:
        d, a, m = int(config["n_dims"]), int(config["n_actions"]), int(config.get("memory", 50_000))
        p = 2 * int(config.get("max_leaves", 4096)) - 1
        per_node = (PLAN_COUNT_A + 3 * a) + (1 + 2 * d) + a * (4 + 2 * d)
        return 8 * (p * per_node + m * (4 + 2 + 2 * d) + META_SIZE + N_PARAMS_FIXED + d)

    def _expected_params(self) -> np.ndarray:
        thresholds = [self.sample_threshold, self.state_variance_threshold, self.reward_variance_threshold]
        return np.concatenate([thresholds, self.delta_scale, [self.terminal_variance_threshold]]).astype(np.float64)

    # -- persistence ------------------------------------------------------------------------------------------

    @property
    def config(self) -> dict[str, Any]:
        return {
            "n_dims": self.n_dims,
            "n_actions": self.n_actions,
            "low": self.low.copy(),
            "high": self.high.copy(),
            "delta_scale": self.delta_scale.copy(),
            "sample_threshold": self.sample_threshold,
            "state_variance_threshold": self.state_variance_threshold,
            "reward_variance_threshold": self.reward_variance_threshold,
            "split_rule": self.split_rule,
            "memory": self.memory,
            "max_leaves": self.max_leaves,
            "terminal_variance_threshold": self.terminal_variance_threshold,
        }

    def validate(self) -> None:
        """Raise ValueError unless the arrays match the configuration and are a sound tree (tree_invariants)."""
        expected = self._expected_params()
        if not np.array_equal(self.params, expected):
            raise ValueError(f"tree arrays: params {self.params.tolist()} differ from the configuration {expected.tolist()}")
        if self.meta[SPLIT_RULE] != SPLIT_RULES[self.split_rule]:
            raise ValueError(f"tree arrays: split rule code {self.meta[SPLIT_RULE]} differs from {self.split_rule!r}")
        for name in ("node_float", "leaf_stats", "sample_float"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"tree arrays: {name} holds NaN or infinite values")
        root = self.node_float[0, BOX_LOW:]
        if not np.array_equal(root, np.concatenate([self.low, self.high])):
            raise ValueError(f"tree arrays: the root's box {root.tolist()} differs from low/high of the configuration")
        code, index = tree_check(self.struct())
        if code != 0:
            raise ValueError("tree arrays: " + CHECK_MESSAGES[code].format(i=index))

    # -- the operations ---------------------------------------------------------------------------------------

    def _state(self, name: str, state: Any) -> np.ndarray:
        return check_vector(name, state, self.n_dims)

    def _action(self, action: Any) -> int:
        return check_int("action", action, 0, self.n_actions - 1)

    def _leaf(self, leaf: Any) -> int:
        leaf = int(leaf)
        if not (0 <= leaf < self.meta[N_NODES] and self.node_int[leaf, LEFT] == -1):
            raise ValueError(f"{leaf} is not a leaf of this tree")
        return leaf

    def insert(self, state: Any, action: int, next_state: Any, reward: float, terminal: bool) -> bool:
        """Learn from one real transition (Algorithm 2 step 7); returns whether its leaf was split."""
        s, s_next, a = self._state("state", state), self._state("next_state", next_state), self._action(action)
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {reward!r}")
        return bool(tree_insert(self.struct(), s, a, s_next, float(reward), bool(terminal)))

    def lookup(self, state: Any) -> int:
        """The id of the leaf whose box holds ``state``."""
        return int(tree_lookup(self.struct(), self._state("state", state)))

    def predict(self, state: Any, action: int) -> tuple[bool, np.ndarray, float, bool]:
        """(known, μ (d,) in the state's units, r̄, terminal) for (state, action); known=False: no sample there."""
        mu = np.zeros(self.n_dims)
        known, reward, terminal = tree_predict(self.struct(), self._state("state", state), self._action(action), mu)
        return bool(known), mu, float(reward), bool(terminal)

    def split_candidates(self, leaf: int, action: int) -> list[dict[str, float]]:
        """The candidate split values of (leaf, action) with their eq. 11 scores, ignoring condition 1.

        Empty when none of conditions 2-4 holds or a group is empty. Keys: dim, value, range, score, valid.
        """
        leaf, action = self._leaf(leaf), self._action(action)
        # conditions 2-4 only: tree_split_key with N_th = -1
        params = self.params.copy()
        params[N_TH] = -1.0
        key = tree_split_key(self.leaf_stats, params, leaf, action)
        if key < 0:
            return []
        table = np.empty((self.n_dims * N_SPLIT, N_CANDIDATE_COLUMNS))
        rows = tree_split_candidates(self.struct(), leaf, action, key, table)
        return [
            {
                "dim": int(row[C_DIM]),
                "value": float(row[C_VALUE]),
                "range": float(row[C_RANGE]),
                "score": float(row[C_SCORE]),
                "valid": bool(row[C_VALID]),
            }
            for row in table[: max(rows, 0)]
        ]

    # -- introspection ----------------------------------------------------------------------------------------

    @property
    def n_leaves(self) -> int:
        return int(self.meta[N_LEAVES])

    @property
    def n_nodes(self) -> int:
        return int(self.meta[N_NODES])

    @property
    def depth(self) -> int:
        """Depth of the deepest leaf (the root alone has depth 0)."""
        return int(self.meta[MAX_DEPTH])

    @property
    def n_samples(self) -> int:
        """Samples currently stored (at most ``memory``)."""
        return int(self.meta[RING_SIZE])

    @property
    def n_inserts(self) -> int:
        return int(self.meta[N_INSERTS])

    def leaf_ids(self) -> np.ndarray:
        """Node ids of the leaves, ascending."""
        n = self.n_nodes
        return np.flatnonzero(self.node_int[:n, LEFT] == -1)

    def leaf_box(self, leaf: int) -> tuple[np.ndarray, np.ndarray]:
        leaf, d = self._leaf(leaf), self.n_dims
        return self.node_float[leaf, BOX_LOW : box_high_col(d)].copy(), self.node_float[leaf, box_high_col(d) :].copy()

    def leaves(self) -> list[Leaf]:
        """Every leaf with its box and per-action statistics (means in state units, variances in scale units)."""
        d, a = self.n_dims, self.n_actions
        out = []
        for leaf in self.leaf_ids():
            stats = self.leaf_stats[leaf]
            n = stats[:, COUNT]
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = stats[:, SUM_DELTA : sum_delta_sq_col(d)] / n[:, None]
                var = np.maximum(stats[:, sum_delta_sq_col(d) : sum_reward_col(d)] / n[:, None] - mean**2, 0.0)
                mean_r = stats[:, sum_reward_col(d)] / n
                var_r = np.maximum(stats[:, sum_reward_sq_col(d)] / n - mean_r**2, 0.0)
                term = stats[:, sum_terminal_col(d)] / n
            low, high = self.leaf_box(leaf)
            out.append(
                Leaf(
                    node=int(leaf),
                    depth=int(self.node_int[leaf, DEPTH]),
                    low=low,
                    high=high,
                    counts=n.astype(np.int64),
                    mean_delta=mean * self.delta_scale,
                    var_delta=var,
                    mean_reward=mean_r,
                    var_reward=var_r,
                    terminal_rate=term,
                    plan_count=int(self.node_int[leaf, PLAN_COUNT]),
                    plan_counts=self.node_int[leaf, PLAN_COUNT_A : PLAN_COUNT_A + a].copy(),
                )
            )
        return out

    def partition_2d(self, dims: tuple[int, int] = (0, 1)) -> np.ndarray:
        """Leaf boxes projected on two dimensions, (n_leaves, 4): [x_low, y_low, x_high, y_high] (for plotting)."""
        if len(dims) != 2 or not all(isinstance(k, (int, np.integer)) and 0 <= k < self.n_dims for k in dims):
            raise ValueError(f"dims must be two dimensions in [0, {self.n_dims}), got {dims!r}")
        leaves = self.leaf_ids()
        low = self.node_float[leaves, BOX_LOW : box_high_col(self.n_dims)]
        high = self.node_float[leaves, box_high_col(self.n_dims) :]
        x, y = dims
        return np.stack([low[:, x], low[:, y], high[:, x], high[:, y]], axis=1)

    def samples(self) -> dict[str, np.ndarray]:
        """Copies of the stored samples, oldest first: state, action, delta (state units), reward, terminal, leaf."""
        n, d = self.n_samples, self.n_dims
        order = np.arange(n) if n < self.memory else (np.arange(n) + self.meta[RING_POS]) % n
        rows = self.sample_float[order]
        return {
            "state": rows[:, S_STATE : S_STATE + d].copy(),
            "action": self.sample_int[order, S_ACTION].copy(),
            "delta": rows[:, s_delta_col(d) : s_delta_col(d) + d] * self.delta_scale,
            "reward": rows[:, s_reward_col(d)].copy(),
            "terminal": rows[:, s_terminal_col(d)] > 0.5,
            "leaf": self.sample_int[order, S_LEAF].copy(),
        }

    def __repr__(self) -> str:
        return (
            f"TreeModel(n_dims={self.n_dims}, n_actions={self.n_actions}, split_rule={self.split_rule!r}, "
            f"n_leaves={self.n_leaves}, depth={self.depth}, n_samples={self.n_samples}/{self.memory})"
        )
