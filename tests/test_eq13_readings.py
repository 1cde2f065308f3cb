"""The readings of eq. 13 that ERTSQ offers as options (delta_q, planning_counts, exploration_log), each checked on
the planning kernel itself: one planning update of Algorithm 4 on a model that has learnt, with its arrays arranged
so that the reading decides the action."""

from __future__ import annotations

import math

import numpy as np
import pytest
from planning_arrays import step_struct_of

from sb3_ertsq import ERTSQ
from sb3_ertsq.common.kernels import STAT_PLANNING_UPDATES, q_target
from sb3_ertsq.core.rng import seed_state
from sb3_ertsq.models.state_memory import state_memory_draw
from sb3_ertsq.models.tree.layout import PLAN_COUNT, PLAN_COUNT_A
from sb3_ertsq.planning.action_selection import select_action
from sb3_ertsq.planning.tree_planning import DELTA_Q_PREDICTED, planning_update
from sb3_ertsq.representation.uniform_grid import cell_of

ENV = "MountainCarEnv-v0"


def learnt(**kwargs):
    """A model that has learnt 3,000 steps (a split tree, a full I_R), its step's values, their StructRef and its
    hyperparameters' record."""
    model = ERTSQ(ENV, seed=0, **kwargs).learn(3_000)
    return (model, *step_struct_of(model))


def plan_once(model, struct, record, lam, nu=0.5):
    """One planning update with β = 0.5, λ = ``lam`` and ν = ``nu`` (the model's reading of eq. 13 otherwise)."""
    record["learning_rate"], record["exploration_weight"], record["unvisited_count"] = 0.5, lam, nu
    return planning_update(struct, record[0])


def planned_leaf_action(before, after):
    """The (leaf, action) whose planning count one update raised."""
    changed = np.argwhere(after[:, PLAN_COUNT_A : PLAN_COUNT_A + 3] != before[:, PLAN_COUNT_A : PLAN_COUNT_A + 3])
    assert len(changed) == 1
    return int(changed[0, 0]), int(changed[0, 1])


def test_the_default_reading_is_predicted_leaf_log():
    """ΔQ predicted by the tree is the default since docs/study.md confirmed it on held-out seeds."""
    model = ERTSQ(ENV)
    assert (model.delta_q, model.planning_counts, model.exploration_log) == ("predicted", "leaf", "log")
    rule = model._planning_rule()
    assert (rule["delta_q"], rule["counts_per_cell"], rule["log1p"], rule["relative_delta_q"]) == (
        DELTA_Q_PREDICTED,
        False,
        False,
        False,
    )


def test_accumulated_delta_q_sums_real_updates_and_planning_resets_it():
    """T = 0: the real updates alone; the accumulated ΔQ of a pair is the sum of its |δ|, at least the latest one
    and larger where the pair was updated more than once. Planning a pair resets its sum to 0."""
    latest = ERTSQ(ENV, seed=1, planning_steps=0, delta_q="latest").learn(3_000)
    summed = ERTSQ(ENV, seed=1, planning_steps=0, delta_q="accumulated").learn(3_000)
    np.testing.assert_array_equal(latest.policy.q_table, summed.policy.q_table)  # ΔQ does not steer acting
    dq_latest, dq_summed = latest.learner_state.view("delta_q"), summed.learner_state.view("delta_q")
    assert np.all(dq_summed >= dq_latest - 1e-12) and np.sum(dq_summed > dq_latest + 1e-9) > 10

    model, arrays, struct, record = learnt(delta_q="accumulated")
    delta_q, stats = arrays["delta_q"], arrays["stats"]
    reset = 0
    for _ in range(20):
        delta_q[:] = 1.0
        updates = stats[STAT_PLANNING_UPDATES]
        assert plan_once(model, struct, record, lam=0.0)
        made = stats[STAT_PLANNING_UPDATES] > updates  # the leaf knew the action: a Q-update was made
        assert np.count_nonzero(delta_q != 1.0) == (1 if made else 0)
        if made:
            assert np.count_nonzero(delta_q == 0.0) == 1  # the planned pair, and only it, starts again from 0
            reset += 1
    assert reset >= 10


def test_predicted_delta_q_picks_the_action_with_the_largest_predicted_error():
    """λ = 0: the action is argmax_a |r̄ + γ max Q(s') - Q(s, a)| over the tree's predictions for the drawn state,
    whatever the stored ΔQ says (which here favours action 0 strongly)."""
    model, arrays, struct, record = learnt(delta_q="predicted")
    tree, grid = model.tree_model, model.grid
    decided = 0
    for _ in range(40):
        arrays["delta_q"][:] = 0.0
        arrays["delta_q"][:, 0] = 1e6
        # the state the update will draw: the PRNG's next draw from I_R, as state_memory_draw makes it
        row = arrays["recorded_states_rows"][state_memory_draw(arrays["recorded_states"], arrays["rng"].copy())]
        q = arrays["q"].copy()
        s = cell_of(row, grid.low, grid.high, grid.bins)
        errors = []
        for b in range(3):
            known, mu, reward, terminal = tree.predict(row, b)
            point = np.clip(row + mu, grid.low, grid.high)
            s_next = cell_of(point, grid.low, grid.high, grid.bins)
            target = q_target(grid.kernel(), q, reward, s_next, point, terminal, model.gamma)
            errors.append(abs(target - q[s, b]) if known else 0.0)
        before = arrays["tree_node_int"].copy()
        assert plan_once(model, struct, record, lam=0.0)
        _, action = planned_leaf_action(before, arrays["tree_node_int"])
        ranked = sorted(errors)
        if ranked[-1] > ranked[-2] + 1e-12:
            assert action == int(np.argmax(errors))
            decided += 1
    assert decided >= 10


def test_cell_counts_decide_where_leaf_counts_would_not():
    """λ = 1 (the bonus alone): per-cell counts that leave action 1 unplanned pick action 1, while the leaf counts
    (which leave action 0 unplanned) are not read; the cell's counts go up by one."""
    model, arrays, struct, record = learnt(planning_counts="cell")
    cell_counts, node_int = arrays["cell_plan_counts"], arrays["tree_node_int"]
    assert cell_counts.shape == (model.grid.n_cells, 4)
    for _ in range(10):
        cell_counts[:] = [10, 5, 0, 5]
        node_int[:, PLAN_COUNT] = 10
        node_int[:, PLAN_COUNT_A : PLAN_COUNT_A + 3] = [0, 5, 5]
        assert plan_once(model, struct, record, lam=1.0)
        raised = np.argwhere(cell_counts != [10, 5, 0, 5])
        assert len(raised) == 2 and raised[0, 1] == 0 and raised[1, 1] == 2  # total and action 1 of one cell


def test_leaf_counts_are_the_default():
    model, arrays, struct, record = learnt()
    node_int = arrays["tree_node_int"]
    assert arrays["cell_plan_counts"].shape == (1, 4)
    node_int[:, PLAN_COUNT] = 10
    node_int[:, PLAN_COUNT_A : PLAN_COUNT_A + 3] = [0, 5, 5]
    before = node_int.copy()
    assert plan_once(model, struct, record, lam=1.0)
    assert planned_leaf_action(before, node_int)[1] == 0


@pytest.mark.parametrize(("reading", "bonus_at_one"), [("log", False), ("log1p", True)])
def test_log1p_gives_a_bonus_from_the_first_planning_update(reading, bonus_at_one):
    """C_Node(i) = 1: log 1 = 0 leaves ΔQ to decide (action 0); log(1 + 1) gives the unplanned actions a bonus
    λ sqrt(log 2 / ν) that outweighs (1 - λ)|ΔQ| + λ sqrt(log 2 / 1)."""
    model, arrays, struct, record = learnt(exploration_log=reading, delta_q="latest")  # ΔQ is set by hand below
    node_int = arrays["tree_node_int"]
    for _ in range(10):
        arrays["delta_q"][:] = [1.0, 0.0, 0.0]
        node_int[:, PLAN_COUNT] = 1
        node_int[:, PLAN_COUNT_A : PLAN_COUNT_A + 3] = [1, 0, 0]
        before = node_int.copy()
        assert plan_once(model, struct, record, lam=0.9)
        _, action = planned_leaf_action(before, node_int)
        assert (action != 0) == bonus_at_one


def test_log1p_scores_by_hand():
    counts = np.array([[1, 0, 0]])
    lam, nu = 0.9, 0.5
    scores = [(1 - lam) * 1.0 + lam * math.sqrt(math.log(2) / 1), lam * math.sqrt(math.log(2) / nu)]
    assert scores[1] > scores[0]
    picks = {
        select_action(np.array([1.0, 0.0, 0.0]), counts, 0, 0, 1.0, lam, nu, seed_state(k), False, True) for k in range(20)
    }
    assert picks == {1, 2}


@pytest.mark.parametrize("planner", ["lockstep"])
@pytest.mark.parametrize("reading", [{"delta_q": "accumulated"}, {"delta_q": "predicted"}, {"planning_counts": "cell"}])
def test_each_reading_runs_the_same_in_the_planner_process(planner, reading):
    inline = ERTSQ(ENV, seed=4, **reading).learn(2_000)
    with ERTSQ(ENV, seed=4, planner=planner, **reading) as other:
        other.learn(2_000)
        np.testing.assert_array_equal(inline.policy.q_table, other.policy.q_table)
        np.testing.assert_array_equal(
            inline.learner_state.view("cell_plan_counts"), other.learner_state.view("cell_plan_counts")
        )


@pytest.mark.parametrize("reading", [{"delta_q": "accumulated"}, {"delta_q": "predicted"}, {"planning_counts": "cell"}])
def test_each_reading_saves_and_loads(tmp_path, reading):
    model = ERTSQ(ENV, seed=5, **reading).learn(1_500)
    model.save(tmp_path / "m.zip")
    loaded = ERTSQ.load(tmp_path / "m.zip", env=ENV)
    assert {key: getattr(loaded, key) for key in reading} == reading
    assert loaded._planning_rule() == model._planning_rule()
    for name in ("delta_q", "cell_plan_counts"):
        np.testing.assert_array_equal(loaded.learner_state.view(name), model.learner_state.view(name))
    loaded.learn(500)  # and it goes on learning with its reading


def test_unknown_readings_are_refused_with_the_choices():
    for name in ("delta_q", "planning_counts", "exploration_log"):
        with pytest.raises(ValueError, match=name):
            ERTSQ(ENV, **{name: "other"})
