"""Smoke test of the speed benchmark: `--quick` runs every case and writes a row for each (no timing is checked)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from scripts_util import load_script

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "bench_speed.py"


def _load_benchmark() -> ModuleType:
    return load_script(SCRIPT)


@pytest.mark.slow
def test_quick_run_writes_every_case(tmp_path: Path) -> None:
    """`bench_speed.py --quick --output X` exits 0 and X has one result row per case, the machine, ratios and targets."""
    output = tmp_path / "bench.md"
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--output", str(output)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    text = output.read_text()
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    cases = _load_benchmark().make_cases(1.0, tmp_path)
    assert len({(case.label, case.env_id) for case in cases}) == len(cases)
    for case in cases:
        assert any(row.startswith(f"| {case.label} | `{case.env_id}` |") for row in rows), (case.label, case.env_id)
    for heading in ("### Machine", "### Ratios", "### Targets", "### How measured", "Quick smoke run"):
        assert heading in text
    assert "QLearning / DQN" in text
    assert text.count("**PASS**") + text.count("**MISS**") == 8  # one verdict per target of bench_speed.TARGETS


def test_quick_does_not_overwrite_the_report(tmp_path: Path) -> None:
    """--quick alone writes no report; a full run writes docs/benchmarks.md; --output wins in both modes."""
    bench = _load_benchmark()
    assert bench.report_path(bench.parse_args(["--quick"])) is None
    assert bench.report_path(bench.parse_args([])) == ROOT / "docs" / "benchmarks.md"
    target = tmp_path / "b.md"
    assert bench.report_path(bench.parse_args(["--quick", "--output", str(target)])) == target
    assert bench.report_path(bench.parse_args(["--output", str(target)])) == target


@pytest.mark.slow
def test_gym_envs_quick_run_writes_every_case(tmp_path: Path) -> None:
    """`bench_gym_envs.py --quick --output X` exits 0; X has a row per case and env, the ratios and the verdict."""
    script = ROOT / "benchmarks" / "bench_gym_envs.py"
    output = tmp_path / "bench.md"
    result = subprocess.run(
        [sys.executable, str(script), "--quick", "--output", str(output)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    text = output.read_text()
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    for env_id in ("MountainCar-v0", "Acrobot-v1", "CartPole-v1"):
        for label in ("raw `env.step`", "`QLearning.learn()`, fast path", "`ERTSQ.learn()`, DummyVecEnv path"):
            assert any(row.startswith(f"| {label}") and f"`{env_id}`" in row for row in rows), (label, env_id)
        assert any(row.startswith("| QLearning fast path / raw `env.step` |") and f"`{env_id}`" in row for row in rows)
    assert "Quick smoke run" in text and text.count("**PASS**") + text.count("**MISS**") == 1


@pytest.mark.slow
def test_toy_text_quick_run_writes_every_case(tmp_path: Path) -> None:
    """`bench_toy_text.py --quick --output X` exits 0; X has a row per case and env and the ratios to raw env.step."""
    output = tmp_path / "bench.md"
    result = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_toy_text.py"), "--quick", "--output",
                             str(output)], cwd=tmp_path, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    rows = [line for line in output.read_text().splitlines() if line.startswith("| ")]
    for env_id in ("FrozenLake-v1", "Taxi-v4", "CliffWalking-v1", "Blackjack-v1"):
        for label in ("raw `env.step`", "`QLearning.learn()`", "`ERQLearning.learn()`", "`DynaQ.learn()`"):
            assert any(row.startswith(f"| {label}") and f"`{env_id}`" in row for row in rows), (label, env_id)
        assert any(row.startswith("| `DynaQ.learn()` / raw `env.step` |") and f"`{env_id}`" in row for row in rows)


@pytest.mark.slow
def test_load_memory_quick_run_measures_a_load(tmp_path: Path) -> None:
    """`bench_load_memory.py --quick` exits 0 and reports the load of a valid model: loaded, its peak as a multiple of
    the arrays' bytes (at least the model's own copy of them)."""
    script = ROOT / "benchmarks" / "bench_load_memory.py"
    command = [sys.executable, str(script), "--quick"]
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    row = next(line for line in result.stdout.splitlines() if line.startswith("| valid ERTS-Q model"))
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    assert cells[1] == "loaded" and float(cells[3]) >= 0.5


def test_delta_q_quick_run_times_every_reading_and_writes_nothing(tmp_path: Path) -> None:
    """`bench_delta_q.py --quick` exits 0, prints a row per env and reading with its ratio to the latest reading
    (1.00x for that one), and leaves the page alone."""
    script = ROOT / "benchmarks" / "bench_delta_q.py"
    page = tmp_path / "benchmarks.md"
    result = subprocess.run(
        [sys.executable, str(script), "--quick", "--output", str(page)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    rows = [line for line in result.stdout.splitlines() if line.startswith("| `")]
    assert len(rows) == 6
    assert all(row.rstrip().endswith("1.00x |") for row in rows if "`latest`" in row)
    assert not page.exists()


def test_representations_quick_run_times_every_algorithm_and_representation(tmp_path: Path) -> None:
    """`bench_representations.py --quick` exits 0 and prints a row per algorithm and representation it learns with
    (DynaQ on the grid alone, the partition for the tree methods), the grid's at 1.00x, and writes nothing."""
    script = ROOT / "benchmarks" / "bench_representations.py"
    page = tmp_path / "benchmarks.md"
    result = subprocess.run(
        [sys.executable, str(script), "--quick", "--envs", "MazeEnv-v0", "--output", str(page)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    rows = [line for line in result.stdout.splitlines() if line.startswith("| `")]
    assert len(rows) == 6 + 5 + 3
    assert all(row.split("|")[6].strip() == "1.00x" for row in rows if "| grid |" in row)
    assert sum("tree_partition" in row for row in rows) == 3 and not page.exists()


@pytest.mark.parametrize("algo", ["qlearning", "ertsq"])
def test_the_all_numba_loop_learns_exactly_what_learn_does(algo: str) -> None:
    """The three things `bench_learn_loop.py` times are the same learning: its compiled loop over the env step and the
    step kernel leaves the twin's Q-table bit for bit where `learn()` leaves it, chunked and step by step."""
    bench = load_script(ROOT / "benchmarks" / "bench_learn_loop.py")
    case = bench.Case(algo, "MountainCarEnv-v0", 500)
    try:
        # the twin's loop took one step at set-up (compiling it): the learners take it too
        case.learner.learn(1, reset_num_timesteps=False, log_interval=None)
        case.stepper.learn(1, reset_num_timesteps=False, log_interval=None, callback=bench.EveryStep())
        case.time_learn(3_000)
        case.time_learn(3_000, step_by_step=True)
        case.time_loop(3_000)
        assert not np.array_equal(case.learner.q_table, np.zeros_like(case.learner.q_table))
        assert np.array_equal(case.learner.q_table, case.twin.q_table)
        assert np.array_equal(case.stepper.q_table, case.twin.q_table)
    finally:
        case.close()


def test_learn_loop_quick_run_prints_every_case(tmp_path: Path) -> None:
    """`bench_learn_loop.py --quick` exits 0, prints a row per algorithm and env with the gap, and writes nothing."""
    page = tmp_path / "benchmarks.md"
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_learn_loop.py"), "--quick", "--output", str(page)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    rows = [line for line in result.stdout.splitlines() if line.startswith("| `")]
    assert len(rows) == 4 and all(row.rstrip().endswith("x |") for row in rows)
    assert not page.exists()


def test_protocol_quick_run_prints_both_modes(tmp_path: Path) -> None:
    """`bench_protocol.py --quick` exits 0, prints a row per method and the protocol's wall clock, and writes nothing
    (its two modes recorded the same episode lengths, or it would have failed)."""
    page = tmp_path / "benchmarks.md"
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_protocol.py"), "--quick", "--output", str(page)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    rows = [line for line in result.stdout.splitlines() if line.startswith("| ") and line.rstrip().endswith("x |")]
    assert len(rows) == 6 and "the protocol, wall clock" in result.stdout
    assert not page.exists()
