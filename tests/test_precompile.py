"""``sb3-ertsq compile`` fills numba's cache ahead of time: a later fresh process's first ``learn()`` compiles nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sb3_ertsq.core import numba_cache
from sb3_ertsq.precompile import precompile

ROOT = Path(__file__).resolve().parents[1]
# Uses the algorithms given on the command line as a user would, and reports every function numba compiled meanwhile
# (numba's "numba:compile" event fires on a real compilation only, never on loading from the cache).
PROBE = """
import io, json, sys
from numba.core import event
import sb3_ertsq
from sb3_ertsq.experiment import ALGORITHMS
compiled = []
class Recorder(event.Listener):
    def on_start(self, ev):
        pass
    def on_end(self, ev):
        compiled.append(f"{ev.data['dispatcher'].py_func.__qualname__}{ev.data['args']}")
event.register("numba:compile", Recorder())
for key in sys.argv[1].split(","):
    for env_id in ("MazeEnv-v0", "MountainCarEnv-v0"):
        model = ALGORITHMS[key](env_id, seed=1)
        model.learn(400)
        model.predict(model.get_env().reset(), deterministic=True)
        buffer = io.BytesIO()
        model.save(buffer)
        buffer.seek(0)
        type(model).load(buffer)
        model.close()
        if hasattr(model, "planner"):
            with ALGORITHMS[key](env_id, seed=1, planner="lockstep") as model:
                model.learn(200)
print(json.dumps({"compiled": compiled}))
"""


def run(args: list[str], cache: Path) -> str:
    """Run ``python args`` in a fresh process of this checkout whose numba cache root is ``cache``."""
    env = {**os.environ, numba_cache.CACHE_DIR_ENV_VAR: str(cache)}
    result = subprocess.run(
        [sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900, check=False
    )
    assert result.returncode == 0, result.stderr
    return result.stdout


def cache_files(cache: Path) -> dict[str, int]:
    """numba's index (.nbi) and code (.nbc) files under ``cache`` with their sizes."""
    return {str(path.relative_to(cache)): path.stat().st_size for path in cache.rglob("*.nb[ic]")}


def used_without_compiling(algorithms: str, cache: Path) -> None:
    """A fresh process's use of ``algorithms`` neither compiles (here) nor writes the cache (here or in a planner)."""
    before = cache_files(cache)
    assert any(name.endswith(".nbc") for name in before)
    report = json.loads(run(["-c", PROBE, algorithms], cache).strip().splitlines()[-1])
    assert report["compiled"] == []
    assert cache_files(cache) == before


def test_the_compile_command_makes_the_first_learn_load(tmp_path: Path) -> None:
    """After ``sb3-ertsq compile --algo qlearning`` into an empty cache, QLearning's first learn() loads everything."""
    cache = tmp_path / "cache"
    output = run(["-m", "sb3_ertsq.cli", "compile", "--algo", "qlearning", "--no-gym-env"], cache)
    assert "compiled kernels are in" in output
    used_without_compiling("qlearning", cache)


@pytest.mark.slow
def test_precompile_covers_every_algorithm(tmp_path: Path) -> None:
    """After ``sb3-ertsq compile``, every algorithm and planner mode on both built-in envs runs without compiling."""
    cache = tmp_path / "cache"
    run(["-m", "sb3_ertsq.cli", "compile"], cache)
    used_without_compiling("qlearning,erqlearning,dynaq,treedynaq,ertsq", cache)


def test_precompile_rejects_an_unknown_algorithm() -> None:
    """A misspelt algorithm key is named in the error, before anything is compiled."""
    with pytest.raises(ValueError, match="'ertq'"):
        precompile(["ertq"])
