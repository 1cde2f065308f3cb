"""The TreeModel replay component in its own process: ``planner="lockstep"`` and ``"async"`` (docs/planner.md).

- lockstep gives inline's run bit for bit (Q, tree, I_R, PRNG state, episodes) on both envs, 1 and 4 env copies,
  from scripts with and without a ``__main__`` guard and from ``python -c``, and after a save / load in the middle;
- the planner is a fresh interpreter that imports neither the user's code nor torch;
- async makes exactly T planning updates per real step by the end of ``learn()``, logs its ratio, lag and waits, and
  learns;
- the process starts lazily, survives many ``learn()`` calls and stops on ``close()``, ``with``, garbage collection
  and interpreter exit;
- faults: the planner killed, raising, stopped; the learner killed; Ctrl-C — each with a hard watchdog, and no
  process or shared-memory segment left behind.
"""

from __future__ import annotations

import contextlib
import gc
import hashlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from model_files import data_of, saved, with_data
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure

from sb3_ertsq import ERTSQ, TreeDynaQ
from sb3_ertsq.planning.process import kernels as pk
from sb3_ertsq.planning.process.planner import STOP_GRACE_S, TERMINATE_GRACE_S
from sb3_ertsq.planning.process.protocol import PlannerError, PlannerTimeoutError
from sb3_ertsq.planning.process.shared_arrays import SharedBlock, SharedMemoryError, available_memory
from sb3_ertsq.vec_env.native import NATIVE_VEC_ENVS

pytestmark = pytest.mark.timeout(300, method="thread")
ROOT = Path(__file__).resolve().parents[1]


def digest(model: Any) -> str:
    """Everything learnt: the Q-table and every learner array (tree, I_R, ΔQ, PRNG state, statistics)."""
    sha = hashlib.sha256(np.ascontiguousarray(model.q_table).tobytes())
    for name, array in sorted(model.learner_state.views().items()):
        sha.update(name.encode() + np.ascontiguousarray(array).tobytes())
    sha.update(repr([(info["r"], info["l"]) for info in model.ep_info_buffer]).encode())
    return sha.hexdigest()


def vec_env(env_id: str, n_envs: int, seed: int) -> Any:
    """The built-in env with ``n_envs`` copies (its native VecEnv), seeded."""
    return NATIVE_VEC_ENVS[env_id](n_envs=n_envs, seed=seed)


def shm_entries() -> set[str]:
    """Segments in /dev/shm that a planner could leave: Python's shared_memory names (``psm_*``) and ours.

    (Other tests running in parallel create and remove semaphores and segments of their own meanwhile.)
    """
    names = os.listdir("/dev/shm") if os.path.isdir("/dev/shm") else []
    return {name for name in names if name.startswith("psm_") or "sb3_ertsq" in name}


def planner_children() -> list[int]:
    """The pids of this process's running planner processes (``python -m sb3_ertsq.planning.process``)."""
    children = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as handle:
                fields = handle.read().split(")")[-1].split()
            with open(f"/proc/{entry}/cmdline", "rb") as handle:
                command = handle.read().split(b"\0")
        except OSError:
            continue
        if int(fields[1]) == os.getpid() and fields[0] != "Z" and b"sb3_ertsq.planning.process" in command:
            children.append(int(entry))
    return children


def gone(pid: int, within: float) -> bool:
    """Whether process ``pid`` has ended (or is a zombie awaiting its parent) within ``within`` seconds."""
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as handle:
                if handle.read().split(")")[-1].split()[0] == "Z":
                    return True
        except FileNotFoundError:
            return True
        time.sleep(0.02)
    return False


@pytest.fixture(autouse=True)
def no_leftovers():
    """No planner process and no /dev/shm entry survive a test."""
    before = shm_entries()
    yield
    gc.collect()
    assert not planner_children(), "a planner process outlived its test"
    assert shm_entries() <= before, f"left in /dev/shm: {shm_entries() - before}"


# ---------------------------------------------------------------------------------------------- lockstep == inline
@pytest.mark.parametrize(
    "cls, env_id, n_envs",
    [
        (ERTSQ, "MazeEnv-v0", 1),
        (ERTSQ, "MazeEnv-v0", 4),
        (ERTSQ, "MountainCarEnv-v0", 1),
        (ERTSQ, "MountainCarEnv-v0", 4),
        (TreeDynaQ, "MazeEnv-v0", 4),
        (TreeDynaQ, "MountainCarEnv-v0", 1),
    ],
)
def test_lockstep_equals_inline(cls, env_id, n_envs):
    """After the same seeded learn() calls, lockstep's arrays are inline's, bit for bit."""
    results = {}
    for planner in ("inline", "lockstep"):
        with cls(vec_env(env_id, n_envs, 11), seed=11, planning_steps=7, planner=planner) as model:
            model.learn(3000)
            model.learn(2000, reset_num_timesteps=False)
            results[planner] = digest(model)
            assert model.tree_model.n_leaves > 1
    assert results["lockstep"] == results["inline"]


UNGUARDED = """
import sys
sys.path.insert(0, {tests!r})
from test_planner import digest, vec_env
from sb3_ertsq import ERTSQ
print("the script runs", flush=True)
inline = ERTSQ(vec_env("MazeEnv-v0", 2, 5), seed=5, planner="inline")
inline.learn(4000)
with ERTSQ(vec_env("MazeEnv-v0", 2, 5), seed=5, planner="lockstep") as model:
    model.learn(4000)
    print(digest(model) == digest(inline), flush=True)
"""


@pytest.mark.parametrize("how", ["script", "python -c"])
def test_lockstep_equals_inline_without_a_main_guard(how, tmp_path):
    """No ``if __name__ == "__main__":``: the planner is a fresh interpreter running the package's module, so it never
    imports the user's script (which prints its line once) and the run is inline's, bit for bit."""
    body = UNGUARDED.format(tests=str(Path(__file__).parent))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    if how == "script":
        (tmp_path / "script.py").write_text(body)
        command = [sys.executable, str(tmp_path / "script.py")]
    else:
        command = [sys.executable, "-c", body]
    result = subprocess.run(command, capture_output=True, text=True, timeout=240, env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split("\n")[:2] == ["the script runs", "True"], result.stdout


@pytest.mark.skipif(not os.path.isdir("/proc/self/map_files") and not os.path.exists("/proc/self/maps"), reason="Linux")
def test_the_planner_loads_neither_torch_nor_stable_baselines3():
    """The planner process maps the package's kernels only: no torch library (importing it costs ~1 s a start)."""
    with ERTSQ("MazeEnv-v0", seed=0, planner="lockstep") as model:
        model.learn(200)
        assert model.planner_process is not None
        with open(f"/proc/{model.planner_process.pid}/maps") as handle:
            maps = handle.read()
        assert "numba" in maps and "libtorch" not in maps and "stable_baselines3" not in maps


def test_a_file_saved_with_a_start_method_loads():
    """Files written while the planner took ``planner_start_method`` load; the setting is no longer used."""
    raw = saved(ERTSQ("MazeEnv-v0", seed=0, planner="lockstep"))
    data = data_of(raw)
    data["arguments"]["planner_start_method"] = "spawn"
    loaded = ERTSQ.load(with_data(raw, data))
    assert loaded.planner == "lockstep" and not hasattr(loaded, "planner_start_method")


def test_lockstep_resumed_from_a_save_equals_the_uninterrupted_run(tmp_path):
    uninterrupted = ERTSQ("MountainCarEnv-v0", seed=3, planner="lockstep")
    uninterrupted.learn(4000)
    uninterrupted.learn(4000, reset_num_timesteps=False)
    expected = digest(uninterrupted)
    uninterrupted.close()

    first = ERTSQ("MountainCarEnv-v0", seed=3, planner="lockstep")
    first.learn(4000)
    first.save(tmp_path / "model.zip")
    resumed = ERTSQ.load(tmp_path / "model.zip", env=first.get_env(), force_reset=False)
    # the same env goes on from where it was: its observation and the actions already chosen for it
    resumed._last_obs, resumed._pending_actions = first._last_obs, first._pending_actions
    first.close()
    assert resumed.planner == "lockstep" and resumed.planner_process is None
    resumed.learn(4000, reset_num_timesteps=False)
    assert resumed.planner_process is not None and resumed.planner_process.alive  # the loaded model restarted its planner
    assert digest(resumed) == expected
    resumed.close()


# ---------------------------------------------------------------------------------------------- async
def test_async_plans_t_updates_per_real_step_and_logs_it(tmp_path):
    with ERTSQ("MazeEnv-v0", seed=2, planning_steps=6, planner="async", planner_window=64) as model:
        model.set_logger(configure(str(tmp_path), ["csv"]))
        model.learn(30_000, log_interval=1)
        model.logger.close()
        planner = model.planner_process
        assert planner is not None
        counters = planner.counters
        # after the drain of learn(): exactly T planning updates per real step, the ring fully consumed
        assert counters[pk.INSERTED] == counters[pk.CONSUMED] == 30_000
        assert counters[pk.PLANNED] == 6 * 30_000
        stats = planner.statistics()
        assert stats["planner/updates_per_step"] == 6.0
        assert 0.0 <= stats["planner/learner_wait_fraction"] < 1.0
        header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
        for key in ("planner/updates_per_step", "planner/lag_steps", "planner/learner_wait_fraction"):
            assert key in header
        lags = [float(x) for x in _column(tmp_path / "progress.csv", "planner/lag_steps") if x]
        assert lags and max(lags) <= 64  # never more than the window behind
        # the planner's own statistics reach the model (and the default LearnerStatsCallback that logs them)
        logged = [float(x) for x in _column(tmp_path / "progress.csv", "planning/updates") if x]
        assert logged == sorted(logged) and max(logged) > 0.5 * 6 * 30_000
        assert model.tree_model.n_leaves > 1 and len(model.recorded_states) > 100
        assert np.all(np.isfinite(model.q_table)) and np.any(model.q_table != 0)


def test_async_planning_never_falls_more_than_the_window_behind():
    """The rate limiter of async: after every env.step(), the planner has made T planning updates for every real step
    but the newest planner_window (eq. 13's T per step, at most that far behind). Eight env copies and a slow planner
    (T = 40) keep the limiter busy; the ring alone (window + n_envs slots) would let the lag reach window + 8."""
    window, planning_steps = 16, 40

    class Lag(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.lags: list[float] = []

        def _on_step(self) -> bool:
            counters = self.model.planner_process.counters
            self.lags.append(int(counters[pk.INSERTED]) - int(counters[pk.PLANNED]) / planning_steps)
            return True

    lag = Lag()
    with ERTSQ(vec_env("MazeEnv-v0", 8, 3), seed=3, planning_steps=planning_steps, planner="async",
               planner_window=window) as model:  # fmt: skip
        model.learn(4000, callback=lag)
    assert max(lag.lags) <= window
    assert max(lag.lags) > window / 2  # the planner was behind: the limit was what held acting back


def _column(path: Path, key: str) -> list[str]:
    lines = path.read_text().splitlines()
    index = lines[0].split(",").index(key)
    return [line.split(",")[index] for line in lines[1:]]


def test_async_save_during_learning_is_one_moments_state(tmp_path):
    """A checkpoint saved by a callback while the planner runs loads (its tree is sound)."""

    class Checkpoint(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % 5000 == 0:
                self.model.save(tmp_path / f"at_{self.num_timesteps}.zip")
            return True

    with ERTSQ("MazeEnv-v0", seed=4, planning_steps=15, planner="async") as model:
        model.learn(20_000, callback=Checkpoint())
    for path in sorted(tmp_path.glob("at_*.zip")):
        loaded = ERTSQ.load(path, planner="inline")  # validated: a torn tree would be refused
        assert loaded.tree_model.n_leaves >= 1


def test_too_narrow_window_is_refused():
    model = ERTSQ(vec_env("MazeEnv-v0", 4, 0), planner="async", planner_window=2)
    with pytest.raises(ValueError, match=r"planner_window=2 is narrower than one step of the 4 env copies"):
        model.learn(100)
    model.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"planner": "thread"}, "planner must be one of 'inline', 'lockstep', 'async', got 'thread'"),
        ({"planner_window": 0}, "planner_window"),
        ({"planner_timeout": 0.0}, "planner_timeout"),
    ],
)
def test_bad_planner_arguments_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ERTSQ("MazeEnv-v0", **kwargs)


# ---------------------------------------------------------------------------------------------- lifecycle
def test_lazy_start_many_learns_close_and_with():
    model = ERTSQ("MazeEnv-v0", seed=0, planner="async")
    assert model.planner_process is None and not planner_children()  # nothing until learn()
    model.learn(1000)
    pid = model.planner_process.pid
    for _ in range(3):
        model.learn(1000, reset_num_timesteps=False)
        assert model.planner_process.pid == pid  # the same process across learn() calls
    model.close()
    assert gone(pid, 5.0) and model.planner_process is None
    model.learn(500)  # usable after close: a new planner
    assert model.planner_process.pid != pid
    with model:
        pass
    assert model.planner_process is None


def test_garbage_collection_stops_the_planner():
    model = ERTSQ("MazeEnv-v0", seed=0, planner="lockstep")
    model.learn(500)
    pid = model.planner_process.pid
    del model
    gc.collect()
    assert gone(pid, 5.0)


def _run_script(tmp_path: Path, body: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent(body))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=timeout, env=env)


def test_interpreter_exit_stops_the_planner_without_warnings(tmp_path):
    result = _run_script(
        tmp_path,
        """
        from sb3_ertsq import ERTSQ
        if __name__ == "__main__":
            model = ERTSQ("MazeEnv-v0", seed=0, planner="async")
            model.learn(2000)
            print(model.planner_process.pid, flush=True)
        """,
    )
    assert result.returncode == 0, result.stderr
    assert gone(int(result.stdout.split()[-1]), 5.0)
    assert "resource_tracker" not in result.stderr and "Warning" not in result.stderr, result.stderr


# ---------------------------------------------------------------------------------------------- faults
class KillPlanner(BaseCallback):
    """Sends ``sig`` to the planner process at timestep ``at``; records when."""

    def __init__(self, at: int, sig: int) -> None:
        super().__init__()
        self.at, self.sig, self.sent_at = at, sig, 0.0

    def _on_step(self) -> bool:
        if self.num_timesteps == self.at:
            os.kill(self.model.planner_process.pid, self.sig)  # type: ignore[attr-defined]
            self.sent_at = time.monotonic()
        return True


@pytest.mark.parametrize("planner", ["lockstep", "async"])
def test_planner_killed_mid_learn(planner, tmp_path):
    model = ERTSQ("MazeEnv-v0", seed=1, planning_steps=15, planner=planner)
    model.learn(2000)
    killer = KillPlanner(at=7000, sig=signal.SIGKILL)
    with pytest.raises(PlannerError, match=r"planner process \(pid \d+\) was killed by signal 9"):
        model.learn(10**7, callback=killer, reset_num_timesteps=False)
    assert time.monotonic() - killer.sent_at < 2.0
    assert model.planner_process is None
    assert np.all(np.isfinite(model.q_table)) and np.any(model.q_table != 0)  # the Q-table is intact
    model.save(tmp_path / "after.zip")
    again = ERTSQ.load(tmp_path / "after.zip", env="MazeEnv-v0")
    np.testing.assert_array_equal(again.q_table, model.q_table)
    again.learn(2000)  # trains on, with a new planner
    again.close()
    model.close()


def test_an_exception_in_the_planner_is_raised_with_its_traceback():
    model = ERTSQ("MazeEnv-v0", seed=1, planner="lockstep")
    model.learn(500)
    model.planner_process.conn.send(("no such message",))  # the planner raises ValueError on it
    with pytest.raises(PlannerError, match=r"(?s)raised an exception.*Traceback.*ValueError: unknown message"):
        model.learn(500)
    model.close()


@pytest.mark.parametrize("planner", ["lockstep", "async"])
@pytest.mark.parametrize("when", ["mid-learn", "between learn() calls"])
def test_a_stopped_planner_times_out(planner, when):
    model = ERTSQ("MazeEnv-v0", seed=1, planner=planner, planner_window=16)
    model.learn(500)
    model.planner_timeout = 1.0  # from the next learn() on (the first one kept the default, as a loaded machine may need)
    pid = model.planner_process.pid
    stopper = KillPlanner(at=3000 if when == "mid-learn" else -1, sig=signal.SIGSTOP)
    if when != "mid-learn":
        os.kill(pid, signal.SIGSTOP)
    start = time.monotonic()
    try:
        with pytest.raises(PlannerTimeoutError, match=r"(made no progress|did not answer) within 1 s|for 1 s"):
            model.learn(10**6, callback=stopper)
        # the deadline, then SIGKILL at once: sooner than the deadline plus the grace periods that a stopped planner
        # would only use up (the margin is for a loaded machine)
        assert time.monotonic() - start < 1.0 + STOP_GRACE_S + TERMINATE_GRACE_S - 0.25
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)
    assert gone(pid, 5.0) and model.planner_process is None
    model.learn(500)  # a new planner
    model.close()


def test_an_orphaned_planner_exits_when_its_learner_is_killed(tmp_path):
    script = tmp_path / "learner.py"
    script.write_text(
        textwrap.dedent(
            """
            import sys
            from stable_baselines3.common.callbacks import BaseCallback
            from sb3_ertsq import ERTSQ

            class Announce(BaseCallback):
                def _on_step(self):
                    if self.num_timesteps == 1000:
                        print(self.model.planner_process.pid, flush=True)
                    return True

            if __name__ == "__main__":
                ERTSQ("MazeEnv-v0", planner=sys.argv[1]).learn(10**9, callback=Announce())
            """
        )
    )
    for planner in ("lockstep", "async"):
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        with subprocess.Popen([sys.executable, str(script), planner], stdout=subprocess.PIPE, text=True, env=env) as learner:
            assert learner.stdout is not None
            pid = int(learner.stdout.readline())
            learner.kill()
            learner.wait(timeout=10)
        assert gone(pid, 5.0), f"the {planner} planner outlived its learner"


@pytest.mark.parametrize("planner", ["lockstep", "async"])
def test_ctrl_c_leaves_no_process_and_a_savable_model(planner, tmp_path):
    class Interrupt(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps == 3000:
                os.kill(os.getpid(), signal.SIGINT)
            return True

    # as in an interactive session: Python's own SIGINT handler (a process started in the background with `&` or
    # nohup inherits SIGINT ignored, and then Ctrl-C does nothing, planner or not)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _interrupt_learning(planner, Interrupt, tmp_path)
    finally:
        signal.signal(signal.SIGINT, previous)


def _interrupt_learning(planner: str, interrupt: type[BaseCallback], tmp_path: Path) -> None:
    model = ERTSQ("MazeEnv-v0", seed=2, planner=planner)
    with pytest.raises(KeyboardInterrupt):
        model.learn(10**7, callback=interrupt())
    assert model.planner_process is None and not planner_children()
    assert 3000 <= model.num_timesteps < 10**7
    model.save(tmp_path / "interrupted.zip")
    ERTSQ.load(tmp_path / "interrupted.zip").tree_model.validate()


def test_shared_memory_that_cannot_be_reserved_is_a_clear_error():
    too_many = int(min(available_memory(), 1 << 50) // 8) * 2
    with pytest.raises(SharedMemoryError, match=r"could not reserve .* MB of shared memory .* planner='inline'"):
        SharedBlock.create({"huge": (np.dtype(np.float64), (too_many,))})


def test_shared_block_layout_and_attach():
    """Arrays land on their own cache lines; a second mapping of the descriptor sees the same memory."""
    block = SharedBlock.holding({"a": np.arange(3.0), "b": np.ones((2, 5), dtype=np.int64), "c": np.zeros(0)})
    offsets = [offset for *_, offset in block.layout.entries]
    assert all(offset % 64 == 0 for offset in offsets) and len(set(offsets)) == 3
    other = SharedBlock.attach(os.dup(block.fd), block.layout)
    other.arrays["b"][1, 2] = 42
    assert block.arrays["b"][1, 2] == 42 and block.arrays["a"].tolist() == [0.0, 1.0, 2.0]
    other.close()
    block.close()


# ---------------------------------------------------------------------------------------------- the scripts
@pytest.mark.slow
def test_fault_injection_script_quick(tmp_path):
    """scripts/planner_faults.py with one trial per mode and fault: every fault a clear error, nothing leaked."""
    output = tmp_path / "planner.md"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # beside other xdist workers, /dev/shm gains their entries (semaphores, killed workers' leftovers): not ours to count
    alone = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) <= 1
    shm = [] if alone else ["--no-shm-check"]
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "planner_faults.py"), "--trials", "1", "--output", str(output), *shm],
        capture_output=True,
        text=True,
        timeout=280,
        env=env,
    )
    assert result.returncode == 0, result.stdout + result.stderr[-3000:]
    rows = [
        line.split(" | ")
        for line in output.read_text().splitlines()
        if line.startswith("| lockstep") or line.startswith("| async")
    ]
    assert len(rows) == 4
    for row in rows:
        # a clear error; no hang, crash or leaked process (nor /dev/shm entry, when nothing else runs beside)
        assert row[3] == "1" and row[5:8] == ["0", "0", "0"] and (row[8] == "0" or not alone)


@pytest.mark.slow
def test_planner_benchmark_quick(tmp_path):
    """benchmarks/bench_planner.py --quick writes a speed row per case and mode and the sample-efficiency rows."""
    output = tmp_path / "bench.md"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_planner.py"), "--quick", "--output", str(output)],
        capture_output=True,
        text=True,
        timeout=280,
        env=env,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    text = output.read_text()
    for mode in ("inline", "lockstep", "async"):
        assert text.count(f"| {mode} |") >= 3
    assert text.count("/ inline |") == 6
