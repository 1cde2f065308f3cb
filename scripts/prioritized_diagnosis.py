"""Why PrioritizedERTSQ plans differently from ERTS-Q: its queue and its Q-table over the episodes of a round.

For each env of the paper (its settings, ``sb3_ertsq/hyperparams/*.yml``) and each of ``--seeds`` seeds, one round
of PrioritizedERTSQ and one of ERTS-Q (and TreeDynaQ) under the paper's protocol; at chosen episodes it records:

- the pairs queued, the share of the planning updates drawn from the queue (the rest fall back to eq. 13) and the
  pushes per real step, since the previous checkpoint (PrioritizedERTSQ only);
- how far learning and planning have spread pessimism over the Q-table: the cells *touched* (some action's Q has
  left its initial 0), the share of those *settled* (every action's has, so the greedy value max_a Q is no longer
  the untouched 0), and the mean greedy value over the touched cells.

Q starts at 0 and every mountain-car step costs -1, so an untouched pair looks better than any touched one; where the
planning updates go decides how soon the agent's greedy policy leaves the states it knows. Printed as Markdown
tables (docs/prioritized-sweeping.md, "Why it loses on the mountain car").

    python scripts/prioritized_diagnosis.py --seeds 5
    python scripts/prioritized_diagnosis.py --quick
"""

from __future__ import annotations

import argparse
import statistics
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_ertsq.experiment import PAPER_PROTOCOL, algorithm_class, paper_hyperparams
from sb3_ertsq.experiment.protocol import parallel_map
from sb3_ertsq.experiment.provenance import git_commit

ALGOS = ("prioritizedertsq", "ertsq", "treedynaq")
CHECKPOINTS = {"MountainCarEnv-v0": (1, 2, 5, 10, 20, 50, 200), "MazeEnv-v0": (1, 2, 5, 10, 20, 50, 500)}


class Probe(BaseCallback):
    """At the end of each checkpoint episode: the queue's numbers and the Q-table's spread over visited cells."""

    def __init__(self, checkpoints: tuple[int, ...]) -> None:
        super().__init__()
        self.checkpoints = set(checkpoints)
        self.last = max(checkpoints)
        self.episodes = 0
        self.rows: list[dict[str, Any]] = []
        self.previous = {"pops": 0, "pushes": 0, "steps": 0}

    def _on_step(self) -> bool:
        model: Any = self.model
        if not self.locals["dones"][0]:
            return True
        self.episodes += 1
        if self.episodes in self.checkpoints:
            self.rows.append(self._row(model))
        return self.episodes < self.last

    def _row(self, model: Any) -> dict[str, Any]:
        q = model.q_table
        touched = np.any(q != 0.0, axis=1)
        greedy = q.max(axis=1)
        row: dict[str, Any] = {
            "episode": self.episodes,
            "touched": int(touched.sum()),
            "settled": float(np.mean(greedy[touched] != 0.0)) if touched.any() else 0.0,
            "mean_value": float(greedy[touched].mean()) if touched.any() else 0.0,
        }
        counts = getattr(model, "sweep_counts", None)
        if counts is not None:
            steps = int(model.num_timesteps)
            planned = (steps - self.previous["steps"]) * model.planning_steps
            row["queue"] = model.queue_size
            row["from_queue"] = (counts["pops"] - self.previous["pops"]) / planned if planned else 0.0
            row["pushes_per_step"] = (counts["pushes"] - self.previous["pushes"]) / max(1, steps - self.previous["steps"])
            self.previous = {"pops": counts["pops"], "pushes": counts["pushes"], "steps": steps}
        return row


def one_round(job: tuple[str, str, int, int]) -> list[dict[str, Any]]:
    algo, env_id, seed, episodes = job
    model: Any = algorithm_class(algo)(env_id, seed=seed, **paper_hyperparams(algo, env_id))
    checkpoints = tuple(c for c in CHECKPOINTS[env_id] if c <= episodes) or (episodes,)
    probe = Probe(checkpoints)
    model.learn(episodes * PAPER_PROTOCOL[env_id].max_episode_steps, callback=probe, log_interval=None)
    return [{"algo": algo, "env": env_id, "seed": seed, **row} for row in probe.rows]


def table(rows: list[dict[str, Any]], env_id: str) -> str:
    episodes = sorted({r["episode"] for r in rows if r["env"] == env_id})
    lines = [
        f"#### {env_id} (median over seeds)",
        "",
        "| episode | " + " | ".join(f"{a}: cells touched / share settled / mean max Q" for a in ALGOS) + " | "
        "prioritizedertsq: queued / planning from the queue / pushes per step |",
        "|---|" + "---|" * (len(ALGOS) + 1),
    ]
    for episode in episodes:
        cells = [str(episode)]
        for algo in ALGOS:
            mine = [r for r in rows if r["env"] == env_id and r["algo"] == algo and r["episode"] == episode]
            if not mine:
                cells.append("–")
                continue
            touched = statistics.median(r["touched"] for r in mine)
            settled = statistics.median(r["settled"] for r in mine)
            value = statistics.median(r["mean_value"] for r in mine)
            cells.append(f"{touched:.0f} / {settled:.2f} / {value:.2f}")
        mine = [r for r in rows if r["env"] == env_id and r["algo"] == ALGOS[0] and r["episode"] == episode]
        if mine:
            queue = statistics.median(r["queue"] for r in mine)
            share = statistics.median(r["from_queue"] for r in mine)
            pushes = statistics.median(r["pushes_per_step"] for r in mine)
            cells.append(f"{queue:,.0f} / {share:.2f} / {pushes:.1f}")
        else:
            cells.append("–")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5, help="rounds per method and env (seeds 0, 1, ...)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="one seed, a few episodes")
    args = parser.parse_args(argv)
    envs = list(CHECKPOINTS)
    episodes = {env_id: 3 if args.quick else PAPER_PROTOCOL[env_id].episodes for env_id in envs}
    seeds = 1 if args.quick else args.seeds
    jobs = [(algo, env_id, seed, episodes[env_id]) for env_id in envs for algo in ALGOS for seed in range(seeds)]
    rows = [row for result in parallel_map(one_round, jobs, args.workers) for row in result]
    print(f"python scripts/prioritized_diagnosis.py --seeds {seeds} (commit {git_commit()})\n")
    for env_id in envs:
        print(table(rows, env_id) + "\n")


if __name__ == "__main__":
    main()
