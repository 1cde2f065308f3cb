"""PrioritizedERTSQ: the indexed max-heap, the queue that real steps fill, the sweep that pops it and queues the
predecessors the tree confirms, the fallback to eq. 13, and the files that hold it all."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from model_files import rewrite, saved
from planning_arrays import step_struct_of

from sb3_ertsq import ERTSQ, DamagedModelFileError, PrioritizedERTSQ
from sb3_ertsq.common.kernels import q_target
from sb3_ertsq.core.structs import make_struct
from sb3_ertsq.models.tree.layout import PLAN_COUNT_A
from sb3_ertsq.prioritized_erts_q.priority_queue import (
    SIZE,
    PriorityQueueArrays,
    heap_pop,
    heap_problems,
    heap_push,
    new_heap,
)
from sb3_ertsq.prioritized_erts_q.sweeping import (
    file_predecessor,
    prioritized_step,
    sweep_update,
)
from sb3_ertsq.representation.uniform_grid import cell_of

ENV = "MountainCarEnv-v0"


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.integers(0, 19), st.floats(0.0, 100.0)), max_size=80))
def test_heap_matches_a_reference(operations):
    """push-or-raise and pop-max against a dict: the same pops, each key queued once, a valid heap throughout."""
    heap = new_heap(20)
    arrays = (heap["keys"], heap["priorities"], heap["position"], heap["meta"])
    queue = make_struct(PriorityQueueArrays, heap)
    reference: dict[int, float] = {}
    for is_push, key, priority in operations:
        if is_push or not reference:
            heap_push(queue, key, priority)
            reference[key] = max(priority, reference.get(key, -1.0))
        else:
            popped, value = heap_pop(queue)
            assert value == max(reference.values())
            assert reference.pop(popped) == value
        assert heap["meta"][SIZE] == len(reference)
        assert heap_problems(*arrays) == []
    drained = [heap_pop(queue) for _ in range(len(reference))]
    assert dict(drained) == reference
    assert [value for _, value in drained] == sorted(reference.values(), reverse=True)
    assert heap_pop(queue) == (-1, 0.0)


def test_heap_problems_name_a_damaged_heap():
    heap = new_heap(8)
    queue = make_struct(PriorityQueueArrays, heap)
    for key, priority in [(3, 1.0), (5, 4.0), (1, 2.0)]:
        heap_push(queue, key, priority)
    broken = heap["priorities"].copy()
    broken[0] = -1.0
    assert "max-heap" in heap_problems(heap["keys"], broken, heap["position"], heap["meta"])[0]
    position = heap["position"].copy()
    position[3] = 7
    assert "positions" in heap_problems(heap["keys"], heap["priorities"], position, heap["meta"])[0]
    assert "size" in heap_problems(heap["keys"], heap["priorities"], heap["position"], np.array([9]))[0]


def test_with_nothing_ever_queued_it_is_erts_q():
    """θ = inf queues nothing: every planning update falls back to eq. 13, so the run is ERTSQ's, bit for bit."""
    prioritized = PrioritizedERTSQ(ENV, seed=3, priority_threshold=float("inf")).learn(4_000)
    erts_q = ERTSQ(ENV, seed=3).learn(4_000)
    np.testing.assert_array_equal(prioritized.policy.q_table, erts_q.policy.q_table)
    assert prioritized.sweep_counts == {"pops": 0, "pushes": 0} and prioritized.queue_size == 0


def test_real_steps_queue_their_pairs_and_planning_draws_from_the_queue():
    model = PrioritizedERTSQ(ENV, seed=1, planning_steps=0).learn(500)
    assert model.sweep_counts["pops"] == 0 and 0 < model.queue_size <= 500  # one key per (row, action) at most
    model = PrioritizedERTSQ(ENV, seed=1, planning_steps=3).learn(2_000)
    counts = model.sweep_counts
    assert counts["pops"] > 0 and counts["pushes"] >= counts["pops"]


def learnt(**kwargs):
    """A model that has learnt 3,000 steps (a split tree, a full I_R), its step's values, their StructRef and its
    hyperparameters' record."""
    model = PrioritizedERTSQ(ENV, seed=0, **kwargs).learn(3_000)
    return (model, *step_struct_of(model))


def test_a_sweep_pops_the_largest_pair_and_queues_only_confirmed_predecessors():
    model, arrays, struct, record = learnt(priority_threshold=0.0)
    record["learning_rate"] = 0.5
    n_actions, tree, grid = model.n_actions, model.tree_model, model.grid
    checked = 0
    for _ in range(30):
        size = arrays["queue_meta"][SIZE]
        if size == 0:
            break
        top_key, top_priority = arrays["queue_keys"][0], arrays["queue_priorities"][0]
        assert top_priority == arrays["queue_priorities"][:size].max()
        before = {
            int(k): float(p) for k, p in zip(arrays["queue_keys"][:size], arrays["queue_priorities"][:size], strict=True)
        }
        counts_before = arrays["tree_node_int"][:, PLAN_COUNT_A : PLAN_COUNT_A + n_actions].sum(axis=0)
        assert sweep_update(struct, record[0])
        counts_after = arrays["tree_node_int"][:, PLAN_COUNT_A : PLAN_COUNT_A + n_actions].sum(axis=0)
        assert int(np.argmax(counts_after - counts_before)) == top_key % n_actions  # the popped pair was planned
        row = arrays["recorded_states_rows"][top_key // n_actions]
        s = cell_of(row, grid.low, grid.high, grid.bins)
        size = arrays["queue_meta"][SIZE]
        after = {int(k): float(p) for k, p in zip(arrays["queue_keys"][:size], arrays["queue_priorities"][:size], strict=True)}
        filed = set(arrays["predecessors"][s][arrays["predecessors"][s] >= 0].tolist())
        q = arrays["q"]
        for key, priority in after.items():
            if key in before and before[key] >= priority:
                continue  # not touched by this sweep
            # a newly queued (or raised) pair: filed under s, predicted into s, at the size of its update
            assert key in filed
            point = arrays["recorded_states_rows"][key // n_actions]
            known, mu, reward, terminal = tree.predict(point, key % n_actions)
            s_next = cell_of(np.clip(point + mu, grid.low, grid.high), grid.low, grid.high, grid.bins)
            assert known and s_next == s
            s_point = cell_of(point, grid.low, grid.high, grid.bins)
            assert priority == pytest.approx(
                abs(q_target(grid.kernel(), q, reward, s_next, point, terminal, model.gamma) - q[s_point, key % n_actions])
            )
            checked += 1
    assert checked > 0


def test_predecessors_are_filed_once_and_the_newest_replace_the_oldest():
    _, arrays, struct, _ = learnt(predecessors_per_cell=2)
    arrays["predecessors"][7] = -1
    arrays["predecessor_count"][7] = 0
    for key in (11, 11, 12, 13):
        file_predecessor(struct, 7, key)
    assert sorted(arrays["predecessors"][7].tolist()) == [12, 13] and arrays["predecessor_count"][7] == 3


def test_the_step_kernel_is_the_classes():
    model = PrioritizedERTSQ(ENV, priority_threshold=0.25)
    assert model._step_kernel() is prioritized_step
    assert (
        model._hyperparameters()["priority_threshold"] == 0.25
        and model.hyperparameter_record.names[-1] == "priority_threshold"
    )


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="inline only"):
        PrioritizedERTSQ(ENV, planner="lockstep")
    with pytest.raises(ValueError, match="priority_threshold"):
        PrioritizedERTSQ(ENV, priority_threshold=-1.0)
    with pytest.raises(ValueError, match="predecessors_per_cell"):
        PrioritizedERTSQ(ENV, predecessors_per_cell=0)


def test_a_file_with_a_broken_queue_is_refused():
    model = PrioritizedERTSQ(ENV, seed=2).learn(1_000)
    assert model.queue_size > 1
    raw = saved(model)
    member = "arrays/learner_state/queue_priorities.npy"
    priorities = np.load(io.BytesIO(zipfile.ZipFile(io.BytesIO(raw)).read(member)))
    priorities[0] = -5.0
    damaged = io.BytesIO()
    np.save(damaged, priorities)
    with pytest.raises(DamagedModelFileError, match="max-heap"):
        PrioritizedERTSQ.load(io.BytesIO(rewrite(raw, {member: damaged.getvalue()})))
    assert PrioritizedERTSQ.load(io.BytesIO(raw)).queue_size == model.queue_size


@pytest.mark.slow
def test_the_diagnosis_script_reads_the_queue_and_the_q_table(tmp_path):
    """`scripts/prioritized_diagnosis.py --quick` runs each method once per env and prints a row per checkpoint with
    the queue's numbers for PrioritizedERTSQ (docs/prioritized-sweeping.md quotes its full run)."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "prioritized_diagnosis.py"
    result = subprocess.run(
        [sys.executable, str(script), "--quick", "--workers", "1"], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "#### MountainCarEnv-v0" in result.stdout and "#### MazeEnv-v0" in result.stdout
    rows = [line for line in result.stdout.splitlines() if line.startswith("| 1 |")]
    assert len(rows) == 2 and all(line.count(" / ") == 8 for line in rows)  # 4 cells of 3 figures each
