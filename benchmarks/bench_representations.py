"""What each Q representation costs per env step: ``learn()`` of every algorithm on the grid, with tile coding and
(the tree methods) on the tree's partition, side by side, and the memory of its Q-table.

On the paper's built-in envs (their YAML settings, ``sb3_ertsq/hyperparams/<algo>.yml``) and on gymnasium's classic
control (the tuned tile-coded entries of ``sb3_ertsq/hyperparams/tile_coding/<algo>.yml`` where they exist, for every
representation, so that only the representation differs), each (env, algorithm, representation) model is warmed up,
then timed once per round, in turn, so that the machine's load falls on all of them alike. The table gives the
median steps/s over rounds, the ratio to the grid, the Q-table's size, and on classic control the ratio to SB3's
DQN with rl-zoo3's settings (its steps/s timed in the same rounds, over a tenth of the steps, after its learning
starts). Written to ``docs/benchmarks.md`` (section ``representations``).

    python benchmarks/bench_representations.py           # 5 rounds of 20,000 steps per case
    python benchmarks/bench_representations.py --quick   # smoke run: 1 round of 500 steps, printed only
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from pathlib import Path
from typing import Any

from sb3_ertsq.experiment import ALGORITHMS
from sb3_ertsq.experiment.baselines import RL_ZOO3_DQN
from sb3_ertsq.experiment.hyperparams import EXTRA_KEYS, default_hyperparams_file, load_hyperparams
from sb3_ertsq.experiment.provenance import machine
from sb3_ertsq.experiment.report import update_section

ROOT = Path(__file__).resolve().parents[1]
ENVS = ("MazeEnv-v0", "MountainCarEnv-v0", "MountainCar-v0", "Acrobot-v1", "CartPole-v1")
ALGOS = ("qlearning", "erqlearning", "dynaq", "treedynaq", "ertsq", "prioritizedertsq")
TREE_ALGOS = ("treedynaq", "ertsq", "prioritizedertsq")
TILES = {"representation": "tile_coding", "representation_kwargs": {"tilings": 8}}
# CartPole's velocities are unbounded: the bounds of experiments/classic-control.yml
CARTPOLE_BOUNDS = [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]


def settings(algo: str, env_id: str) -> dict[str, Any]:
    """The case's settings without its representation: the env's YAML entry (tile-coded where the paper has none)."""
    variant = None if env_id in ("MazeEnv-v0", "MountainCarEnv-v0") else "tile_coding"
    entry, notice = load_hyperparams(default_hyperparams_file(algo, variant), env_id)
    if notice is not None:
        entry, _ = load_hyperparams(default_hyperparams_file(algo), env_id)
    found = {key: value for key, value in entry.items() if key not in (*EXTRA_KEYS, "policy_kwargs")}
    if env_id == "CartPole-v1":
        found.setdefault("bounds", CARTPOLE_BOUNDS)
    return found


def representations(algo: str, env_id: str) -> dict[str, dict[str, Any] | None]:
    """The case's representations: the grid, tile coding (8 tilings; the tuned ones where there are), the partition."""
    entry, _ = load_hyperparams(default_hyperparams_file(algo, "tile_coding"), env_id)
    tiles = entry.get("policy_kwargs") or TILES
    cases: dict[str, dict[str, Any] | None] = {"grid": None}
    if algo != "dynaq":
        cases["tile_coding"] = tiles
    if algo in TREE_ALGOS:
        cases["tree_partition"] = {"representation": "tree_partition"}
    return cases


def describe(policy_kwargs: dict[str, Any] | None) -> str:
    if policy_kwargs is None:
        return "grid"
    kwargs = policy_kwargs.get("representation_kwargs") or {}
    details = ", ".join(f"{key} {value}" for key, value in kwargs.items())
    return f"{policy_kwargs['representation']}" + (f" ({details})" if details else "")


def measure(rounds: int, steps: int, envs: tuple[str, ...]) -> list[dict[str, Any]]:
    """Steps/s of every case, one value per round, and its Q-table's bytes."""
    warnings.filterwarnings("ignore", category=UserWarning)
    cases: list[dict[str, Any]] = []
    for env_id in envs:
        for algo in ALGOS:
            for name, policy_kwargs in representations(algo, env_id).items():
                model = ALGORITHMS[algo](env_id, seed=0, policy_kwargs=policy_kwargs, **settings(algo, env_id))
                model.learn(min(2_000, steps), log_interval=None)
                cases.append(
                    {
                        "env": env_id,
                        "algo": algo,
                        "representation": name,
                        "described": describe(policy_kwargs),
                        "model": model,
                        "q_bytes": model.q_table.nbytes,
                        "rates": [],
                    }
                )
    dqns = {env_id: dqn(env_id) for env_id in envs if env_id in RL_ZOO3_DQN}
    dqn_steps = max(steps // 10, 100)
    for _ in range(rounds):
        for case in cases:
            start = time.perf_counter()
            case["model"].learn(steps, reset_num_timesteps=False, log_interval=None)
            case["rates"].append(steps / (time.perf_counter() - start))
        for env_id, model in dqns.items():
            start = time.perf_counter()
            model.learn(dqn_steps, reset_num_timesteps=False)
            DQN_RATES.setdefault(env_id, []).append(dqn_steps / (time.perf_counter() - start))
    return cases


# SB3 DQN's steps/s per env, filled by measure()
DQN_RATES: dict[str, list[float]] = {}


def dqn(env_id: str) -> Any:
    """SB3's DQN with rl-zoo3's settings, past its learning start (so every timed step trains as it would)."""
    from stable_baselines3 import DQN

    model = DQN("MlpPolicy", env_id, seed=0, device="cpu", **RL_ZOO3_DQN[env_id])
    return model.learn(int(RL_ZOO3_DQN[env_id]["learning_starts"]) + 500)


def table(cases: list[dict[str, Any]]) -> str:
    lines = [
        "| env | algorithm | representation | median steps/s | min – max | / grid | / SB3 DQN | Q-table |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for case in cases:
        grid = next(
            c for c in cases if c["env"] == case["env"] and c["algo"] == case["algo"] and c["representation"] == "grid"
        )
        median = statistics.median(case["rates"])
        ratio = median / statistics.median(grid["rates"])
        dqn_rates = DQN_RATES.get(case["env"])
        to_dqn = f"{median / statistics.median(dqn_rates):,.0f}x" if dqn_rates else "—"
        lines.append(
            f"| `{case['env']}` | `{ALGORITHMS[case['algo']].__name__}` | {case['described']} | {median:,.0f} | "
            f"{min(case['rates']):,.0f} – {max(case['rates']):,.0f} | {ratio:.2f}x | {to_dqn} | "
            f"{case['q_bytes'] / 2**20:,.2f} MiB |"
        )
    for env_id, rates in DQN_RATES.items():
        lines.append(f"| `{env_id}` | SB3 `DQN` (rl-zoo3) | MLP 256 x 256 | {statistics.median(rates):,.0f} | "
                     f"{min(rates):,.0f} – {max(rates):,.0f} | — | 1x | — |")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=ENVS)
    parser.add_argument("--quick", action="store_true", help="1 round of 500 steps, printed, not written")
    parser.add_argument("--output", type=Path, default=ROOT / "docs" / "benchmarks.md")
    args = parser.parse_args(argv)
    rounds, steps = (1, 500) if args.quick else (args.rounds, args.steps)
    body = table(measure(rounds, steps, tuple(args.envs)))
    info = machine()
    text = (
        "## Q representations: the grid, tile coding, the tree's partition\n\n"
        f"Written by `python benchmarks/bench_representations.py --rounds {rounds} --steps {steps}` on {info['cpu']} "
        f"({info['usable_cores']} usable cores), commit {info['commit']}, {info['date']}: median steps/s of `learn()` "
        f"over {rounds} rounds of {steps:,} steps after 2,000 warm-up steps, every case timed in turn within each "
        "round; the paper's settings on the built-in envs, the tuned tile-coded entries on classic control (the same "
        "settings for each representation of an algorithm). Ratios are to the same algorithm on the grid.\n\n" + body
    )
    print(text)
    if not args.quick:
        update_section(args.output, "representations", text, "Benchmarks")


if __name__ == "__main__":
    main()
