"""What makes each method itself, seen through ``learn()``: tests that fail when a method is wrong.

The component tests check each piece alone; these check that ``learn()`` runs the paper's method: it learns within a
stated budget and planning beats plain Q-learning, eq. 3 is what updates Q, replay and Dyna planning carry value
backwards, the reward table keeps the right experiences, the tree splits where the variance test says so, I_R holds
the visited states, eq. 13's exploration term steers planning, and planning reaches pairs never taken for real.
``scripts/mutation_check.py`` runs these against one-line mutants of the methods.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from planning_arrays import step_struct_of
from stable_baselines3.common.callbacks import BaseCallback, StopTrainingOnMaxEpisodes

from sb3_ertsq import ERTSQ, DynaQ, ERQLearning, QLearning, TreeDynaQ
from sb3_ertsq.experiment import PAPER_PROTOCOL, paper_hyperparams
from sb3_ertsq.experiment.protocol import episodes_to_threshold, run_round
from sb3_ertsq.models.state_memory import StateMemory
from sb3_ertsq.models.tree.layout import LEFT, PARENT, PLAN_COUNT, PLAN_COUNT_A, RIGHT, RING_POS, S_ACTION, S_LEAF
from sb3_ertsq.models.tree.model import TreeModel
from sb3_ertsq.models.tree.split import tree_split_key
from sb3_ertsq.planning.tree_planning import simulated_update

MOUNTAIN_CAR, MAZE = "MountainCarEnv-v0", "MazeEnv-v0"
PLANNERS = (
    ("erqlearning", {"replacement": "time"}),
    ("erqlearning", {"replacement": "reward"}),
    ("dynaq", {}),
    ("treedynaq", {}),
    ("ertsq", {}),
)
# "It learns": episodes until the average length of ROUNDS seeded rounds falls to the paper's threshold (600 steps on the
# mountain car, 1000 in the maze), under the paper's settings; measured at 39 / 46 for Q-learning and 5-18 for the
# planning methods when these budgets were set.
ROUNDS = 3
EPISODES = {MOUNTAIN_CAR: 120, MAZE: 150}
BUDGET = {"qlearning": {MOUNTAIN_CAR: 80, MAZE: 120}, "planning": {MOUNTAIN_CAR: 40, MAZE: 30}}


def episodes_to_paper_threshold(algo: str, env_id: str, overrides: dict[str, Any]) -> int | None:
    protocol = PAPER_PROTOCOL[env_id]
    settings = paper_hyperparams(algo, env_id, overrides)
    rounds = [run_round(algo, env_id, settings, EPISODES[env_id], seed, protocol.max_episode_steps) for seed in range(ROUNDS)]
    return episodes_to_threshold(np.mean([r.lengths for r in rounds], axis=0), protocol.threshold)


@pytest.mark.parametrize("env_id", [MOUNTAIN_CAR, MAZE])
def test_every_method_learns_and_planning_beats_q_learning(env_id: str) -> None:
    """Each method reaches the paper's threshold within its budget, and every planning method before Q-learning."""
    q_learning = episodes_to_paper_threshold("qlearning", env_id, {})
    reached = {f"{algo} {overrides}": episodes_to_paper_threshold(algo, env_id, overrides) for algo, overrides in PLANNERS}
    assert q_learning is not None and q_learning <= BUDGET["qlearning"][env_id], q_learning
    for name, episodes in reached.items():
        assert episodes is not None and episodes <= BUDGET["planning"][env_id], (name, episodes, reached)
        assert episodes < q_learning, (name, episodes, q_learning)


# ---------------------------------------------------------------------------------------------------------------
# Real transitions, recorded where the agent takes them
# ---------------------------------------------------------------------------------------------------------------


class TransitionLog(gym.Wrapper):
    """Records every real transition the agent makes: (i_t, a_t, r, i_{t+1}, terminated)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.log: list[tuple[np.ndarray, int, float, np.ndarray, bool]] = []
        self._state: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        observation, info = self.env.reset(**kwargs)
        self._state = np.array(observation, dtype=np.float64)
        return observation, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        assert self._state is not None
        self.log.append((self._state, int(action), float(reward), np.array(observation, dtype=np.float64), terminated))
        self._state = np.array(observation, dtype=np.float64)
        return observation, reward, terminated, truncated, info


def logged(env_id: str) -> TransitionLog:
    return TransitionLog(gym.make(env_id))


def real_pairs(model: Any, log: TransitionLog) -> set[tuple[int, int]]:
    return {(model.grid.cell(state), action) for state, action, *_ in log.log}


def test_q_learning_is_eq3_on_the_real_transitions() -> None:
    """QLearning's Q-table is, bit for bit, eq. 3 applied in order to the transitions the agent made (truncations
    bootstrap)."""
    env = logged(MAZE)
    settings = paper_hyperparams("qlearning", MAZE)
    model = QLearning(env, seed=1, **settings).learn(6000)
    beta, gamma = settings["learning_rate"], settings["gamma"]
    q = np.zeros_like(model.q_table)
    for state, action, reward, next_state, terminated in env.log:
        s, s_next = model.grid.cell(state), model.grid.cell(next_state)
        # (the gymnasium fast path hands the env's rewards on as float64; SB3's DummyVecEnv would round to float32)
        target = float(reward) + (0.0 if terminated else gamma * q[s_next].max())
        q[s, action] += beta * (target - q[s, action])
    assert len(env.log) == 6000
    np.testing.assert_array_equal(model.q_table, q)


@pytest.mark.parametrize(
    ("cls", "kwargs"),
    [
        (QLearning, {}),
        (ERQLearning, {"planning_steps": 5}),
        (DynaQ, {"planning_steps": 5}),
        (TreeDynaQ, {"planning_steps": 5}),
        (ERTSQ, {"planning_steps": 5}),
    ],
)
def test_only_the_tree_methods_update_pairs_never_taken_for_real(cls: type, kwargs: dict[str, Any]) -> None:
    """Replay and Dyna planning update only (s, a) pairs the agent took; the tree model's planning reaches others."""
    env = logged(MAZE)
    model = cls(env, seed=2, **{**paper_hyperparams(cls.__name__.lower(), MAZE), **kwargs}).learn(8000)
    changed = {(int(s), int(a)) for s, a in zip(*np.nonzero(model.q_table), strict=True)}
    taken = real_pairs(model, env)
    if cls in (TreeDynaQ, ERTSQ):
        assert len(changed - taken) > 10
    else:
        assert changed and changed <= taken


class Corridor(gym.Env):
    """Ten cells in a row: action 1 moves right, 0 left; reaching the last cell gives +1 and ends the episode."""

    observation_space = spaces.Box(0.0, 10.0, shape=(1,), dtype=np.float64)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.x = 0.5
        return np.array([self.x]), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.x = min(max(self.x + (1.0 if int(action) == 1 else -1.0), 0.5), 9.5)
        goal = self.x == 9.5
        return np.array([self.x]), 1.0 if goal else 0.0, goal, False, {}


@pytest.mark.parametrize(
    ("cls", "kwargs"),
    [(QLearning, {}), (ERQLearning, {"replacement": "time"}), (ERQLearning, {"replacement": "reward"}), (DynaQ, {})],
)
def test_replay_and_dyna_planning_carry_value_backwards(cls: type, kwargs: dict[str, Any]) -> None:
    """After the first episode of a corridor with its reward at the end, Q-learning has valued the last step only;
    replayed and planned updates have carried the value to earlier cells."""
    if cls is not QLearning:
        kwargs = {**kwargs, "planning_steps": 300}
    model = cls(Corridor(), seed=0, bins=10, learning_rate=0.5, gamma=0.9, exploration_rate=0.5, **kwargs)
    model.learn(100_000, callback=StopTrainingOnMaxEpisodes(max_episodes=1))
    valued_cells = set(np.nonzero(model.q_table.max(axis=1) > 0)[0].tolist())
    if cls is QLearning:
        assert valued_cells == {8}
    else:
        assert {8, 7, 6} <= valued_cells


@pytest.mark.parametrize("replacement", ["time", "reward"])
def test_experience_table_keeps_the_right_experiences(replacement: str) -> None:
    """Inside learn(), the table holds the last M experiences (time) or the M best by (reward, earlier arrival)."""
    env = logged(MAZE)
    model = ERQLearning(env, seed=4, buffer_size=40, replacement=replacement, planning_steps=2).learn(3000)
    table = model.experience_table
    rewards = np.array([reward for _, _, reward, _, _ in env.log], dtype=np.float64)
    arrivals = np.arange(len(env.log))
    if replacement == "time":
        expected = arrivals[-40:]
    else:
        expected = np.array(sorted(np.lexsort((arrivals, -rewards))[:40]))
    assert len(np.unique(rewards)) > 1
    stored = sorted(table.arrival(slot) for slot in range(table.size))
    assert stored == expected.tolist()
    for slot in range(table.size):
        state, action, reward, next_state, terminated = env.log[table.arrival(slot)]
        # (the gymnasium fast path hands the env's rewards on as float64)
        cells = model.grid.cell(state), model.grid.cell(next_state)
        assert table.experience(slot) == (cells[0], action, cells[1], float(reward), terminated)


class SplitWatch(BaseCallback):
    """Checks, after every real step, the split decision made for the (leaf, action) that received the sample."""

    def __init__(self) -> None:
        super().__init__()
        self.splits = 0
        self.declined = 0

    def _on_training_start(self) -> None:
        self.leaves = self.model.tree_model.n_leaves

    def _on_step(self) -> bool:
        tree = self.model.tree_model
        slot = (tree.meta[RING_POS] - 1) % tree.memory
        leaf, action = int(tree.sample_int[slot, S_LEAF]), int(tree.sample_int[slot, S_ACTION])
        if tree.n_leaves == self.leaves:
            # no split: the conditions failed, or no candidate value was valid
            if tree_split_key(tree.leaf_stats, tree.params, leaf, action) >= 0:
                assert not any(candidate["valid"] for candidate in tree.split_candidates(leaf, action))
                self.declined += 1
            return True
        # a split: the parent's samples (now its two children's) met conditions 1 and (2 or 3)
        assert tree.n_leaves == self.leaves + 1
        parent = tree.node_int[leaf, PARENT]
        children = tree.node_int[parent, LEFT], tree.node_int[parent, RIGHT]
        merged = tree.leaf_stats[children[0], action] + tree.leaf_stats[children[1], action]
        assert tree_split_key(merged.reshape(1, 1, -1), tree.params, 0, 0) >= 0
        self.leaves = tree.n_leaves
        self.splits += 1
        return True


def test_tree_splits_during_learn_exactly_where_the_variance_test_says_so() -> None:
    """In learn(), a sample's leaf splits when conditions 1 and (2 or 3) hold and a valid split value exists, and
    only then; with the variance thresholds out of reach the tree never splits."""
    settings = paper_hyperparams("ertsq", MOUNTAIN_CAR)
    watch = SplitWatch()
    model = ERTSQ(MOUNTAIN_CAR, seed=5, **settings).learn(20_000, callback=watch)
    assert watch.splits == model.tree_model.n_leaves - 1 > 20
    unreachable = {"state_variance_threshold": 1e300, "reward_variance_threshold": 1e300}
    assert ERTSQ(MOUNTAIN_CAR, seed=5, **{**settings, **unreachable}).learn(5000).tree_model.n_leaves == 1


def test_recorded_states_are_the_distinct_states_acted_from() -> None:
    """I_R holds exactly the distinct states the agent acted from (its capacity not reached)."""
    env = logged(MAZE)
    model = TreeDynaQ(env, seed=6, **paper_hyperparams("treedynaq", MAZE)).learn(8000)
    visited = {tuple(state) for state, *_ in env.log}
    recorded = {tuple(row) for row in model.recorded_states.states()}
    assert recorded == visited and len(model.recorded_states) == len(visited) < model.state_memory


@pytest.mark.parametrize("cls", [TreeDynaQ, ERTSQ])
def test_tree_methods_without_planning_are_q_learning_and_keep_delta_q(cls: type) -> None:
    """With T = 0 the tree methods' Q-table is eq. 3 on the real transitions, and ΔQ(s, a) is |δ| of the pair's
    latest update (eq. 13 reads it)."""
    env = logged(MAZE)
    settings = {**paper_hyperparams(cls.__name__.lower(), MAZE), "planning_steps": 0}
    model = cls(env, seed=3, **settings).learn(3000)
    q, delta_q = np.zeros_like(model.q_table), np.zeros_like(model.q_table)
    for state, action, reward, next_state, terminated in env.log:
        s, s_next = model.grid.cell(state), model.grid.cell(next_state)
        delta = float(reward) + (0.0 if terminated else model.gamma * q[s_next].max()) - q[s, action]
        q[s, action] += model.beta * delta
        delta_q[s, action] = abs(delta)
    np.testing.assert_array_equal(model.q_table, q)
    np.testing.assert_array_equal(model.learner_state.view("delta_q"), delta_q)


def test_greedy_ties_are_broken_at_random_in_learn() -> None:
    """With ε = 0 and Q still all zero, the greedy action is a uniform choice among the tied actions."""
    env = TransitionLog(Corridor())
    QLearning(env, seed=0, bins=10, exploration_rate=0.0).learn(400, callback=StopTrainingOnMaxEpisodes(max_episodes=1))
    actions = np.array([action for _, action, *_ in env.log])
    assert 0.35 < actions.mean() < 0.65 and len(actions) > 20


def test_erts_q_and_tree_dyna_q_differ_from_the_same_seed() -> None:
    """The two methods differ only in the planning action, and that difference shows from the same seed."""
    settings = paper_hyperparams("treedynaq", MOUNTAIN_CAR)
    tree_dyna_q = TreeDynaQ(MOUNTAIN_CAR, seed=7, **settings).learn(10_000)
    erts_q = ERTSQ(MOUNTAIN_CAR, seed=7, **settings).learn(10_000)
    assert not np.array_equal(tree_dyna_q.q_table, erts_q.q_table)


def plan_count_spread(model: Any) -> list[int]:
    """max - min of C_Node(i, a) over the actions, for every leaf planned from at least 30 times."""
    tree = model.tree_model
    spreads = []
    for leaf in tree.leaf_ids():
        if tree.node_int[leaf, PLAN_COUNT] >= 30:
            counts = tree.node_int[leaf, PLAN_COUNT_A : PLAN_COUNT_A + tree.n_actions]
            spreads.append(int(counts.max() - counts.min()))
    return spreads


def test_eq13_exploration_term_balances_planning_actions_per_leaf() -> None:
    """With λ = 1, eq. 13 plans the least planned action of each leaf (ties aside), so each leaf's planning counts
    stay within 2 of each other; random planning actions (tree-based Dyna-Q) let them drift apart."""
    settings = paper_hyperparams("ertsq", MOUNTAIN_CAR)
    balanced = plan_count_spread(ERTSQ(MOUNTAIN_CAR, seed=8, **{**settings, "exploration_weight": 1.0}).learn(10_000))
    drifting = plan_count_spread(TreeDynaQ(MOUNTAIN_CAR, seed=8, **paper_hyperparams("treedynaq", MOUNTAIN_CAR)).learn(10_000))
    assert len(balanced) > 10 and max(balanced) <= 2
    assert max(drifting) > 5


def test_simulated_update_is_eq17_then_eq3() -> None:
    """One planning update (Algorithm 4 steps 4-6): i_{t+1} = i_t + μ from the leaf's samples (eq. 17), then eq. 3
    on discrete(i_t), discrete(i_{t+1}) with the leaf's mean reward; C_Node counted."""
    model = ERTSQ(MOUNTAIN_CAR, seed=9, **paper_hyperparams("ertsq", MOUNTAIN_CAR)).learn(3000)
    tree, memory, grid = model.tree_model, model.recorded_states, model.grid
    samples = tree.samples()
    # the model's own step StructRef, over its live arrays
    arrays, struct, record = step_struct_of(model)
    q = arrays["q"]
    checked = 0
    for row in range(0, len(memory), 97):
        point = memory.rows[row]
        leaf, s = tree.lookup(point), grid.cell(point)
        for action in range(tree.n_actions):
            mine = (samples["leaf"] == leaf) & (samples["action"] == action)
            if not mine.any():
                continue
            before = arrays["tree_node_int"][leaf, PLAN_COUNT_A + action]
            mu, reward = samples["delta"][mine].mean(axis=0), samples["reward"][mine].mean()
            terminal = samples["terminal"][mine].mean() > 0.5
            s_next = grid.cell(np.clip(point + mu, grid.low, grid.high))
            target = reward + (0.0 if terminal else model.gamma * q[s_next].max())
            expected = q[s, action] + model.beta * (target - q[s, action])
            assert simulated_update(struct, record[0], row, leaf, s, action)
            assert q[s, action] == pytest.approx(expected, rel=1e-9, abs=1e-12)
            assert arrays["tree_node_int"][leaf, PLAN_COUNT_A + action] == before + 1
            checked += 1
    assert checked > 20
    assert isinstance(tree, TreeModel) and isinstance(memory, StateMemory)
