"""Golden hashes: seeded runs of every algorithm give the same Q-table, learner arrays and episodes as when committed.

A refactoring must leave every method's results bit-identical; this test holds it to that. Each case learns from a
fixed seed on a built-in env (the paper's settings of ``sb3_ertsq/hyperparams/<algo>.yml``) and hashes the Q-table, the
other learned arrays (model, replay table, tree, I_R, PRNG state) and the sequence of episode lengths.

After a change that is *meant* to change results, regenerate the file and say why in the commit::

    python tests/test_golden_hashes.py --write
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

import sb3_ertsq
from sb3_ertsq.common.base_class import TabularAlgorithm
from sb3_ertsq.experiment.protocol import EpisodeRecorder
from sb3_ertsq.vec_env.native import NATIVE_VEC_ENVS

GOLDEN_FILE = Path(__file__).with_name("golden_hashes.json")
HYPERPARAMS = Path(__file__).resolve().parents[1] / "sb3_ertsq" / "hyperparams"
STEPS = 20_000
SEED = 7

# (case name, class, YAML file, overrides)
METHODS = (
    ("QLearning", "QLearning", "qlearning", {}),
    ("ERQLearning-time", "ERQLearning", "erqlearning", {"replacement": "time"}),
    ("ERQLearning-reward", "ERQLearning", "erqlearning", {"replacement": "reward"}),
    ("DynaQ", "DynaQ", "dynaq", {}),
    ("TreeDynaQ", "TreeDynaQ", "treedynaq", {}),
    ("ERTSQ-aom", "ERTSQ", "ertsq", {"split_rule": "aom"}),
    ("ERTSQ-mor", "ERTSQ", "ertsq", {"split_rule": "mor"}),
    ("ERTSQ-uss", "ERTSQ", "ertsq", {"split_rule": "uss"}),
    # eq. 13 with ΔQ the pair's latest |δ|: the default until docs/study.md (its hashes are the old ERTSQ-aom's)
    ("ERTSQ-latest", "ERTSQ", "ertsq", {"delta_q": "latest"}),
    ("PrioritizedERTSQ", "PrioritizedERTSQ", "prioritizedertsq", {}),
)
ENVS = ("MountainCarEnv-v0", "MazeEnv-v0")
N_ENVS = (1, 4)
CASES = [f"{method[0]}/{env_id}/n_envs={n}" for method in METHODS for env_id in ENVS for n in N_ENVS]


def _digest(*arrays: np.ndarray) -> str:
    sha = hashlib.sha256()
    for array in arrays:
        array = np.ascontiguousarray(array)
        sha.update(f"{array.dtype.str}{array.shape}".encode())
        sha.update(array.tobytes())
    return sha.hexdigest()[:20]


def run_case(case: str) -> dict[str, Any]:
    """Learn the case and hash what it learned: ``{"q": ..., "learner_state": ..., "episodes": ...}``."""
    name, env_id, n_envs_text = case.split("/")
    n_envs = int(n_envs_text.removeprefix("n_envs="))
    _, class_name, yaml_name, overrides = next(method for method in METHODS if method[0] == name)
    settings = dict(yaml.safe_load((HYPERPARAMS / f"{yaml_name}.yml").read_text())[env_id])
    for key in ("policy", "n_timesteps"):
        settings.pop(key, None)
    settings.update(overrides)
    cls = getattr(sb3_ertsq, class_name)
    if n_envs == 1:
        env: Any = env_id
    else:
        default = NATIVE_VEC_ENVS[env_id](n_envs=1).grid
        grid = sb3_ertsq.UniformGrid(settings["bins"], default.low, default.high)
        env = NATIVE_VEC_ENVS[env_id](n_envs=n_envs, grid=grid, seed=SEED)
    model = cls(env, seed=SEED, **settings)
    recorder = EpisodeRecorder()
    model.learn(STEPS, callback=recorder, log_interval=None)
    state = model.get_parameters()
    learner = state["learner_state"]
    return {
        "q": _digest(model.q_table),
        "learner_state": _digest(*(learner[key].numpy() for key in sorted(learner))),
        "episodes": _digest(np.asarray(recorder.lengths, dtype=np.int64)),
    }


@pytest.mark.parametrize("case", CASES)
def test_golden_hash(case: str) -> None:
    """The seeded run learns exactly what it learned when the hashes were committed."""
    golden = json.loads(GOLDEN_FILE.read_text())
    assert case in golden, f"no golden hash for {case}: run python tests/test_golden_hashes.py --write"
    assert run_case(case) == golden[case]


def test_every_algorithm_has_golden_hashes() -> None:
    """Every algorithm the package exports is covered, so a new one cannot slip past this check."""
    covered = {method[1] for method in METHODS}
    exported = {name for name in sb3_ertsq.__all__ if isinstance(getattr(sb3_ertsq, name), type)}
    algorithms = {name for name in exported if issubclass(getattr(sb3_ertsq, name), TabularAlgorithm)}
    assert algorithms == covered


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        raise SystemExit(f"usage: python {sys.argv[0]} --write")
    hashes = {case: run_case(case) for case in CASES}
    GOLDEN_FILE.write_text(json.dumps(hashes, indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(hashes)} hashes to {GOLDEN_FILE}")
