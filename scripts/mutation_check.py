"""Mutation check: do the fast tests fail when a method is wrong?

Each mutant changes one line of the package (a copy of it: the checkout is never touched) into a plausible mistake
in one of the five methods, the tree model, I_R, eq. 13 or eq. 3. The fast tests (``-m "not slow"``) then run
against the mutated copy, stopping at the first failure; a mutant is *killed* when a test fails, and *survives*
when the whole fast suite passes. Every mutant must be killed. The golden-hash test is left out: it fails on any
change of results, so it would kill every mutant without saying whether a test of the method's behaviour notices.

Each mutant compiles the package's kernels afresh (the numba cache is keyed by the sources), so a run takes about a
minute per mutant on 2 cores.

    python scripts/mutation_check.py                # every mutant, report to stdout
    python scripts/mutation_check.py --only eq3-no-beta tree-no-q-update
    python scripts/mutation_check.py --list
    python scripts/mutation_check.py --output docs/mutation-check.md
    python scripts/mutation_check.py --only sweep-never --tests tests/test_prioritized_sweeping.py   # kills only
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The longest a single fast test may take against a mutant (the slowest takes ~20 s against the package)
TEST_TIMEOUT_SECONDS = 180


@dataclass(frozen=True)
class Mutant:
    """A one-line change: in ``path`` (relative to the repository), the line holding ``original`` becomes ``mutated``."""

    key: str
    path: str
    original: str
    mutated: str
    what: str


MUTANTS = (
    # eq. 3 and acting
    Mutant(
        "eq3-no-beta",
        "sb3_ertsq/common/kernels.py",
        "    step = learning_rate * delta",
        "    step = delta",
        "eq. 3 without the learning rate β",
    ),
    Mutant(
        "eq3-no-gamma",
        "sb3_ertsq/common/kernels.py",
        "        target += gamma * q_max(representation, q, s_next, next_point)",
        "        target += q_max(representation, q, s_next, next_point)",
        "eq. 3 without the discount γ",
    ),
    Mutant(
        "eq3-bootstraps-terminal",
        "sb3_ertsq/common/kernels.py",
        "    if not terminal:\n        target += gamma * q_max",
        "    if True:\n        target += gamma * q_max",
        "eq. 3 bootstraps past terminal states",
    ),
    Mutant(
        "eq3-cells-no-beta",
        "sb3_ertsq/common/kernels.py",
        "value = q[s, a] + learning_rate * delta",
        "value = q[s, a] + delta",
        "the tabular models' eq. 3 (DynaQ, ERQLearning's replay) without β",
    ),
    Mutant(
        "eq3-cells-bootstraps-terminal",
        "sb3_ertsq/common/kernels.py",
        "    if not terminal:\n        best = q[s_next, 0]",
        "    if True:\n        best = q[s_next, 0]",
        "the tabular models' eq. 3 bootstraps past terminal states",
    ),
    Mutant(
        "greedy-ties-first",
        "sb3_ertsq/common/kernels.py",
        "            if randint(rng, n_best) == 0:",
        "            if False:",
        "greedy ties always go to the first action",
    ),
    Mutant(
        "epsilon-inverted",
        "sb3_ertsq/common/kernels.py",
        "if uniform(rng) < exploration_rate:",
        "if uniform(rng) > exploration_rate:",
        "ε-greedy explores with probability 1 - ε",
    ),
    Mutant(
        "q-learning-no-update",
        "sb3_ertsq/q_learning/q_learning.py",
        "    real_updates(a, h)",
        "    pass",
        "QLearning makes no eq. 3 update",
    ),
    Mutant(
        "advance-to-terminal",
        "sb3_ertsq/common/kernels.py",
        "            state[k, d] = reset_state[k, d]",
        "            state[k, d] = a.next_state[k, d]",
        "after an episode end, i_t is the terminal observation instead of the reset one",
    ),
    # Q-learning with experience replay
    Mutant(
        "fifo-overwrites-one-slot",
        "sb3_ertsq/models/experience_table.py",
        "slot = arrival % capacity",
        "slot = 0",
        "replacement by time overwrites one slot",
    ),
    Mutant(
        "reward-rule-ties-evict",
        "sb3_ertsq/models/experience_table.py",
        "if not reward > rewards[slot]:",
        "if not reward >= rewards[slot]:",
        "replacement by reward evicts on ties",
    ),
    Mutant(
        "replay-newest-only",
        "sb3_ertsq/er_q_learning/er_q_learning.py",
        "        slot = randint(rng, size)",
        "        slot = size - 1",
        "replay draws the newest experience every time",
    ),
    # Dyna-Q
    Mutant(
        "dyna-self-loop",
        "sb3_ertsq/models/dyna_model.py",
        "    transitions[s, a, 0] = s_next",
        "    transitions[s, a, 0] = s",
        "the Dyna model predicts s' = s",
    ),
    Mutant(
        "dyna-first-action-only",
        "sb3_ertsq/models/dyna_model.py",
        "    a = actions[s, 1 + randint(rng, actions[s, 0])]",
        "    a = actions[s, 1]",
        "Dyna planning draws only the first action taken in a state",
    ),
    # Dyna-Q's sample model (transition_model="sample")
    Mutant(
        "sample-model-first-outcome",
        "sb3_ertsq/models/sample_model.py",
        "    draw = randint(rng, total)",
        "    draw = 0",
        "the sample model always plans from a pair's first outcome, whatever the counts",
    ),
    Mutant(
        "sample-model-uncounted",
        "sb3_ertsq/models/sample_model.py",
        "            counts[s, a, k] += 1",
        "            counts[s, a, k] += 0",
        "the sample model does not count a repeated outcome",
    ),
    # the tree model
    Mutant(
        "split-condition-2-flipped",
        "sb3_ertsq/models/tree/split.py",
        "        if var > best_var:",
        "        if var < best_var:",
        "condition 2 picks a variance below σ²_sth",
    ),
    Mutant(
        "aom-one-group",
        "sb3_ertsq/models/tree/split.py",
        "out[0] = (sums[0] / counts[0] + sums[1] / counts[1]) / 2.0",
        "out[0] = sums[0] / counts[0]",
        "eq. 7 averages one group's mean only",
    ),
    Mutant(
        "mu-unscaled",
        "sb3_ertsq/models/tree/kernels.py",
        "mu_out[d] = leaf_stats[leaf, action, SUM_DELTA + d] / n * params[DELTA_SCALE + d]",
        "mu_out[d] = leaf_stats[leaf, action, SUM_DELTA + d] / n",
        "μ of eq. 14 left in grid cells",
    ),
    Mutant(
        "eviction-adds",
        "sb3_ertsq/models/tree/samples.py",
        "leaf_stats[leaf, action, SUM_DELTA + d] += sign * delta",
        "leaf_stats[leaf, action, SUM_DELTA + d] += delta",
        "an evicted sample's Δi is added to the sums instead of subtracted",
    ),
    # I_R
    Mutant(
        "ir-no-dedupe",
        "sb3_ertsq/models/state_memory.py",
        "        if row < 0 or _equal(rows[row], state):",
        "        if row < 0:",
        "I_R never finds a recorded state, so it stores duplicates",
    ),
    # planning from the tree (Algorithm 4)
    Mutant(
        "tree-no-model",
        "sb3_ertsq/planning/tree_planning.py",
        "    tree_insert(a.tree, state, action, next_state, reward, terminated)",
        "    pass",
        "the tree model learns nothing",
    ),
    Mutant(
        "tree-no-q-update",
        "sb3_ertsq/planning/tree_planning.py",
        "    delta = q_update_toward(a.q_representation, a.q, s, point, action, target, h.learning_rate)",
        "    delta = 0.0",
        "a planning step makes no Q update",
    ),
    Mutant(
        "eq17-no-move",
        "sb3_ertsq/models/tree/kernels.py",
        "            next_out[d] = min(max(state[d] + mu_out[d], node_float[0, BOX_LOW + d]), "
        "node_float[0, box_high_col(n_dims) + d])",
        "            next_out[d] = state[d]",
        "eq. 17 predicts i_{t+1} = i_t",
    ),
    Mutant(
        "no-planning-counts",
        "sb3_ertsq/planning/tree_planning.py",
        "    count_planning(a.tree.node_int, leaf, action)",
        "    pass",
        "C_Node(i) and C_Node(i,a) of eq. 13 never counted",
    ),
    Mutant(
        "no-real-delta-q",
        "sb3_ertsq/common/kernels.py",
        "        else:\n            delta_q[a.cell[k], a.actions[k]] = delta",
        "        else:\n            pass",
        "ΔQ of eq. 13 ignores the real updates",
    ),
    # eq. 13
    Mutant(
        "eq13-random-action",
        "sb3_ertsq/planning/action_selection.py",
        "        score = action_score(delta_q[a] / scale, counts[row, first_col + a], log_count, lam, nu)",
        "        score = 0.0",
        "eq. 13 replaced by a uniformly random planning action",
    ),
    Mutant(
        "eq13-lambda-swapped",
        "sb3_ertsq/planning/action_selection.py",
        "    score = (1.0 - lam) * abs(delta_q)",
        "    score = lam * abs(delta_q)",
        "eq. 13 weighs |ΔQ| by λ instead of 1 - λ",
    ),
    # the extensions beyond the paper (docs/paper-notes.md)
    Mutant(
        "terminal-condition-never",
        "sb3_ertsq/models/tree/split.py",
        "    if p * (1.0 - p) > params[sigma2_tth_col(n_dims)]:",
        "    if p > 2.0 and p * (1.0 - p) > params[sigma2_tth_col(n_dims)]:",
        "condition 4 (the terminal flag's variance) never holds",
    ),
    Mutant(
        "relative-delta-q-ignored",
        "sb3_ertsq/planning/action_selection.py",
        "            scale = largest",
        "            scale = 1.0",
        "delta_q_scale='relative' uses the absolute |ΔQ|",
    ),
    Mutant(
        "range-units-are-cells",
        "sb3_ertsq/planning/tree_algorithm.py",
        '        delta_scale = grid.high - grid.low if self.state_variance_units == "range" else grid.cell_width',
        "        delta_scale = grid.cell_width",
        "state_variance_units='range' measures Δi in grid cells",
    ),
    # the readings of eq. 13 (ERTSQ's delta_q, planning_counts, exploration_log; docs/study.md)
    Mutant(
        "accumulated-delta-q-overwrites",
        "sb3_ertsq/common/kernels.py",
        "            delta_q[a.cell[k], a.actions[k]] += delta",
        "            delta_q[a.cell[k], a.actions[k]] = delta",
        "delta_q='accumulated' keeps only the latest |δ| of the real updates",
    ),
    Mutant(
        "accumulated-delta-q-never-reset",
        "sb3_ertsq/planning/tree_planning.py",
        "    a.delta_q[s, action] = 0.0 if h.delta_q == DELTA_Q_ACCUMULATED else abs(delta)",
        "    a.delta_q[s, action] = abs(delta)",
        "delta_q='accumulated' is not reset when the pair is planned",
    ),
    Mutant(
        "predicted-delta-q-ignored",
        "sb3_ertsq/planning/tree_planning.py",
        "    delta_q = predicted_delta_q(a, h, row, leaf, s) if h.delta_q == DELTA_Q_PREDICTED else a.delta_q[s]",
        "    delta_q = a.delta_q[s]",
        "delta_q='predicted' reads the stored ΔQ",
    ),
    Mutant(
        "predicted-delta-q-no-gamma",
        "sb3_ertsq/planning/tree_planning.py",
        "            target = q_target(a.q_representation, q, reward, s_next, next_point, terminal, h.gamma)",
        "            target = reward",
        "delta_q='predicted' leaves out γ max Q(s')",
    ),
    Mutant(
        "cell-counts-not-counted",
        "sb3_ertsq/planning/tree_planning.py",
        "        cell_plan_counts[s, 1 + action] += 1",
        "        cell_plan_counts[s, 1] += 1",
        "planning_counts='cell' counts every planning update as action 0's",
    ),
    Mutant(
        "log1p-ignored",
        "sb3_ertsq/planning/action_selection.py",
        "        log_count = math.log1p(leaf_count) if leaf_count > 0 else 0.0",
        "        log_count = math.log(leaf_count) if leaf_count > 1 else 0.0",
        "exploration_log='log1p' uses log C",
    ),
    # prioritized sweeping (PrioritizedERTSQ, docs/prioritized-sweeping.md)
    Mutant(
        "sweep-never",
        "sb3_ertsq/prioritized_erts_q/sweeping.py",
        "        if a.queue.meta[SIZE] > 0:",
        "        if False:",
        "PrioritizedERTSQ never plans from its queue (always eq. 13)",
    ),
    Mutant(
        "predecessors-unchecked",
        "sb3_ertsq/prioritized_erts_q/sweeping.py",
        "        if not known or s_next != s:",
        "        if not known:",
        "predecessors are queued even where the tree predicts another cell",
    ),
    Mutant(
        "predecessors-never-filed",
        "sb3_ertsq/prioritized_erts_q/sweeping.py",
        "        file_predecessor(a, a.next_cell[k], key)",
        "        pass",
        "real transitions are never filed as predecessors",
    ),
    Mutant(
        "heap-min-first",
        "sb3_ertsq/prioritized_erts_q/priority_queue.py",
        "        if priorities[parent] >= priorities[i]:",
        "        if priorities[parent] <= priorities[i]:",
        "the priority queue sifts the wrong way (not a max-heap)",
    ),
    # the planner process (sb3_ertsq/planning/process/kernels.py; docs/planner.md)
    Mutant(
        "planner-loses-next-state",
        "sb3_ertsq/planning/process/kernels.py",
        "            a.ring_next_state[slot, d] = a.next_state[k, d]",
        "            a.ring_next_state[slot, d] = a.state[k, d]",
        "the learner hands the planner i_t as i_{t+1}: the planner's tree learns Δi = 0",
    ),
    Mutant(
        "planner-delta-q-accumulates",
        "sb3_ertsq/planning/process/kernels.py",
        "    real_updates_tracking(a, h, h.delta_q == DELTA_Q_ACCUMULATED)",
        "    real_updates_tracking(a, h, True)",
        "with a planner process, ΔQ of the real updates always accumulates (whatever delta_q says)",
    ),
    Mutant(
        "planner-window-ignored",
        "sb3_ertsq/planning/process/kernels.py",
        "    if inserted + n - consumed > capacity or h.planning_steps * (inserted + n - h.planner_window) > planned:",
        "    if inserted + n - consumed > capacity:",
        "async: the rate limiter lets acting run ahead of planning as far as the ring allows",
    ),
    # the representation seam (sb3_ertsq/representation/)
    Mutant(
        "row-of-always-zero",
        "sb3_ertsq/representation/uniform_grid.py",
        "        return cell_of(point, representation.low, representation.high, representation.bins)",
        "        return 0",
        "the grid's compiled row_of puts every simulated state in cell 0",
    ),
    Mutant(
        "active-row-weight",
        "sb3_ertsq/representation/uniform_grid.py",
        "        weights[0] = 1.0",
        "        weights[0] = 0.5",
        "the grid's active row weighs 1/2",
    ),
    Mutant(
        "top-edge-to-first-cell",
        "sb3_ertsq/representation/uniform_grid.py",
        "            k = bins[d] - 1",
        "            k = 0",
        "points on or above a grid's upper bound go to the first cell instead of the last",
    ),
    # beyond the grid: tile coding, the tree's partition, eligibility traces (docs/representations.md)
    Mutant(
        "tiles-no-offsets",
        "sb3_ertsq/representation/tile_coding.py",
        "            u = (point[d] - low[d]) * scale[d] + offsets[j, d]",
        "            u = (point[d] - low[d]) * scale[d]",
        "every tiling lies on the first: no offsets, no generalization beyond one tile",
    ),
    Mutant(
        "tiles-full-step",
        "sb3_ertsq/representation/tile_coding.py",
        "        share = step / coded.shape[0]",
        "        share = step",
        "each of the k tiles moves by β δ, Q by k β δ",
    ),
    Mutant(
        "er-points-not-stored",
        "sb3_ertsq/er_q_learning/er_q_learning.py",
        "                table_points[slot, 0, d] = a.state[k, d]",
        "                table_points[slot, 0, d] = 0.0",
        "ERQLearning under tile coding replays from the origin instead of the experience's state",
    ),
    Mutant(
        "partition-children-reset",
        "sb3_ertsq/planning/tree_partition.py",
        "                q[node, b] = q[parent, b]",
        "                q[node, b] = 0.0",
        "new leaves of the tree's partition start from 0 instead of their parent's Q",
    ),
    Mutant(
        "traces-no-decay",
        "sb3_ertsq/common/traces.py",
        "        factor = h.gamma * h.trace_decay",
        "        factor = h.gamma",
        "Q(λ)'s traces decay by γ alone",
    ),
    Mutant(
        "traces-never-cut",
        "sb3_ertsq/common/traces.py",
        "            _clear(a, k)  # Watkins: an exploratory action ends the greedy return",
        "            pass",
        "Q(λ)'s traces go on past exploratory actions (naive Q(λ), not Watkins's)",
    ),
)


def apply(mutant: Mutant, package_root: Path) -> None:
    """Write ``mutant`` into the copy at ``package_root``; the original text must occur exactly once."""
    target = package_root / mutant.path
    source = target.read_text()
    if source.count(mutant.original) != 1:
        raise ValueError(f"{mutant.key}: {mutant.original!r} occurs {source.count(mutant.original)} times in {mutant.path}")
    target.write_text(source.replace(mutant.original, mutant.mutated))


def copy_repository(target: Path) -> Path:
    """The package as the checkout lays it out (the installed wheel's layout too), importable from ``target``."""
    shutil.copytree(ROOT / "sb3_ertsq", target / "sb3_ertsq", ignore=shutil.ignore_patterns("__pycache__"))
    return target


def run_tests(copy: Path, cache: Path, workers: int, tests: list[str] | None = None) -> tuple[bool, str]:
    """Run the fast tests (or the files ``tests`` of them) against the package in ``copy``; (passed, the first failing
    test or the summary line)."""
    env = {**os.environ, "PYTHONPATH": str(copy), "SB3_ERTSQ_CACHE_DIR": str(cache)}
    targets = [str(ROOT / test) for test in tests] if tests else [str(ROOT / "tests")]
    command = [
        sys.executable, "-m", "pytest", *targets, "-x", "-q", "-p", "no:cacheprovider", "-m", "not slow",
        "--ignore", str(ROOT / "tests" / "test_golden_hashes.py"), "-o", "addopts=", "-n", str(workers),
        # a mutant that makes a test run far longer than it does (a split search on every step) is caught too
        f"--timeout={TEST_TIMEOUT_SECONDS}", "--timeout-method=thread",
        "--rootdir", str(ROOT), "-c", str(ROOT / "pyproject.toml"),
    ]  # fmt: skip
    result = subprocess.run(command, cwd=copy, env=env, capture_output=True, text=True, timeout=3600)
    lines = result.stdout.strip().splitlines()
    failed = [line for line in lines if line.startswith(("FAILED", "ERROR"))]
    timed_out = [line for line in (result.stdout + result.stderr).splitlines() if "Timeout" in line and "+++" in line]
    evidence = failed[0] if failed else (timed_out[0].strip("+ ") if timed_out else (lines[-1] if lines else ""))
    if result.returncode != 0 and copy.name == "unmutated":
        # the unmutated package must pass: show why it did not (the error lines and the output's end)
        errors = [line for line in lines if line.startswith("E ")][:20]
        evidence += "\n" + "\n".join(errors + lines[-40:] + result.stderr.strip().splitlines()[-20:])
    return result.returncode == 0, evidence


def check(
    mutants: list[Mutant], workers: int, log: bool = True, tests: list[str] | None = None
) -> list[tuple[Mutant, bool, str, float]]:
    """Run the fast tests against each mutant; (mutant, killed, evidence, seconds) per mutant."""
    results = []
    with tempfile.TemporaryDirectory(prefix="sb3_ertsq-mutants-") as scratch:
        for index, mutant in enumerate(mutants, start=1):
            start = time.perf_counter()
            copy = copy_repository(Path(scratch) / mutant.key)
            apply(mutant, copy)
            passed, evidence = run_tests(copy, Path(scratch) / "cache", workers, tests)
            seconds = time.perf_counter() - start
            results.append((mutant, not passed, evidence, seconds))
            shutil.rmtree(copy, ignore_errors=True)
            if log:
                verdict = "killed" if not passed else "SURVIVED"
                print(f"[{index}/{len(mutants)}] {mutant.key}: {verdict} ({seconds:.0f} s) {evidence}", flush=True)
    return results


def report(results: list[tuple[Mutant, bool, str, float]], command: str) -> str:
    killed = sum(1 for _, k, _, _ in results if k)
    lines = [
        "# Mutation check",
        "",
        f"`{command}` — {killed} of {len(results)} mutants killed by the fast tests (the golden hashes left out).",
        "",
        "| mutant | file | the mistake | verdict | first failing test |",
        "|---|---|---|---|---|",
    ]
    for mutant, was_killed, evidence, _ in results:
        # pytest names the test relative to the working folder (the copy): keep it from tests/ on
        test = re.sub(r"^.*?(?=tests/)", "", evidence.removeprefix("FAILED ").split(" - ")[0])
        verdict = "killed" if was_killed else "**survived**"
        lines.append(f"| `{mutant.key}` | `{mutant.path}` | {mutant.what} | {verdict} | `{test}` |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", metavar="KEY", help="run only these mutants")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    parser.add_argument("--workers", type=int, default=2, help="pytest-xdist workers per test run")
    parser.add_argument("--output", type=Path, help="also write the report (Markdown) here")
    parser.add_argument(
        "--tests",
        nargs="+",
        metavar="FILE",
        help="run only these test files (relative to the repository): a mutant they kill fails the whole suite too, "
        "so kills are as good as the full run's; one that survives them needs the full run",
    )
    args = parser.parse_args(argv)
    chosen = list(MUTANTS)
    if args.only:
        unknown = sorted(set(args.only) - {m.key for m in MUTANTS})
        if unknown:
            parser.error(f"unknown mutants {unknown}; --list shows them")
        chosen = [m for m in MUTANTS if m.key in args.only]
    if args.list:
        for mutant in chosen:
            print(f"{mutant.key:28s} {mutant.path}: {mutant.what}")
        return 0
    # the unmutated copy must pass, or a failure would say nothing about the mutants
    baseline = check(
        [Mutant("unmutated", "sb3_ertsq/version.py", "__version__", "__version__", "none")], args.workers, tests=args.tests
    )
    if baseline[0][1]:
        print(f"the unmutated package fails the fast tests: {baseline[0][2]}", file=sys.stderr)
        return 2
    results = check(chosen, args.workers, tests=args.tests)
    text = report(results, " ".join(["python scripts/mutation_check.py", *(argv if argv is not None else sys.argv[1:])]))
    print(text)
    if args.output:
        args.output.write_text(text)
    return 0 if all(killed for _, killed, _, _ in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
