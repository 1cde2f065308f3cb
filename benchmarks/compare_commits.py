"""Speed of two commits side by side: ``learn()`` steps per second of every algorithm, in alternating fresh processes.

Each commit is checked out in a temporary git worktree; the same probe (built from the public API only, so it runs
on old commits too) times ``learn()`` of each algorithm on the paper's settings in a fresh process of that commit,
the commits alternating round by round so that a slow spell of the machine hits both alike. The report gives, per
case, the median steps per second of each commit and the ratio of the medians.

    python benchmarks/compare_commits.py 1b2aa5d            # that commit against HEAD
    python benchmarks/compare_commits.py 1b2aa5d HEAD --rounds 5
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from sb3_ertsq.experiment.provenance import machine
from sb3_ertsq.experiment.report import update_section

ROOT = Path(__file__).resolve().parents[1]
# (class, env id, YAML file, timed steps): every algorithm on both of the paper's envs, about a second each before
# chunked learning
CASES = tuple(
    (cls_name, env_id, yaml_name, steps)
    for cls_name, yaml_name, steps in (
        ("QLearning", "qlearning", 500_000),
        ("ERQLearning", "erqlearning", 300_000),
        ("DynaQ", "dynaq", 300_000),
        ("TreeDynaQ", "treedynaq", 200_000),
        ("ERTSQ", "ertsq", 100_000),
        ("PrioritizedERTSQ", "prioritizedertsq", 100_000),
    )
    for env_id in ("MountainCarEnv-v0", "MazeEnv-v0")
)
PROBE = """
import json, sys, time, yaml
import sb3_ertsq
cls_name, env_id, yaml_path, steps = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
settings = dict(yaml.safe_load(open(yaml_path))[env_id])
for key in ("policy", "n_timesteps"):
    settings.pop(key, None)
cls = getattr(sb3_ertsq, cls_name)
cls(env_id, seed=0, **settings).learn(2000)
model = cls(env_id, seed=0, **settings)
start = time.perf_counter()
model.learn(steps)
print(json.dumps({"steps_per_s": steps / (time.perf_counter() - start), "package": sb3_ertsq.__file__}))
"""


def checkout(commit: str, folder: Path) -> Path:
    """A worktree of ``commit``, laid out so that ``import sb3_ertsq`` from it finds its own envs (commits before the
    single layout kept them in a top-level ``envs/`` folder mapped into the package)."""
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", "-f", str(folder), commit], check=True, capture_output=True
    )
    envs = folder / "sb3_ertsq" / "envs"
    if not envs.exists() and not envs.is_symlink():
        envs.symlink_to(folder / "envs", target_is_directory=True)
    return folder


def probe(tree: Path, case: tuple[str, str, str, int], cache: Path) -> float:
    cls_name, env_id, yaml_name, steps = case
    env = {**os.environ, "PYTHONPATH": str(tree), "SB3_ERTSQ_CACHE_DIR": str(cache)}
    # the package's own folder, or scripts/hyperparams in commits before the single layout
    yaml_path = next(
        folder / f"{yaml_name}.yml"
        for folder in (tree / "sb3_ertsq" / "hyperparams", tree / "scripts" / "hyperparams")
        if (folder / f"{yaml_name}.yml").exists()
    )
    result = subprocess.run(
        [sys.executable, "-c", PROBE, cls_name, env_id, str(yaml_path), str(steps)],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=900,
    )
    line = json.loads(result.stdout.strip().splitlines()[-1])
    if not Path(line["package"]).resolve().is_relative_to(tree.resolve()):
        raise RuntimeError(f"the probe imported {line['package']}, not the worktree {tree}")
    return float(line["steps_per_s"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("base", help="the earlier commit")
    parser.add_argument("head", nargs="?", default="HEAD", help="the later commit (default: HEAD)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds")
    parser.add_argument("--output", type=Path, default=None, help="also write the table as a section of this page")
    args = parser.parse_args(argv)
    rates: dict[tuple[str, str, str], list[float]] = {}
    with tempfile.TemporaryDirectory(prefix="sb3_ertsq-compare-") as scratch:
        trees = {
            label: checkout(commit, Path(scratch) / label) for label, commit in (("base", args.base), ("head", args.head))
        }
        try:
            for round_index in range(args.rounds):
                for case in CASES:
                    # the order of the two commits alternates with the round
                    for label in ("base", "head") if round_index % 2 == 0 else ("head", "base"):
                        rate = probe(trees[label], case, Path(scratch) / f"cache-{label}")
                        rates.setdefault((label, case[0], case[1]), []).append(rate)
                        print(f"round {round_index + 1}: {label} {case[0]} on {case[1]}: {rate:,.0f} steps/s", flush=True)
        finally:
            for tree in trees.values():
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
    lines = [f"| case | {args.base} (median steps/s) | {args.head} (median steps/s) | ratio |", "|---|---|---|---|"]
    for cls_name, env_id, _, _ in CASES:
        base = statistics.median(rates[("base", cls_name, env_id)])
        head = statistics.median(rates[("head", cls_name, env_id)])
        lines.append(f"| `{cls_name}.learn()` on `{env_id}` | {base:,.0f} | {head:,.0f} | {head / base:.2f}x |")
    table = "\n".join(lines)
    print("\n" + table)
    if args.output is not None:
        info = machine()
        command = " ".join(["python benchmarks/compare_commits.py", *(argv if argv is not None else sys.argv[1:])])
        body = (
            f"## Two commits side by side\n\nWritten by `{command}` ({info['date']}, {info['cpu']}): `learn()` of each "
            f"algorithm on the paper's settings, in fresh processes of each commit, the commits alternating over "
            f"{args.rounds} rounds; medians.\n\n{table}"
        )
        update_section(args.output, "compare-commits", body, title="Benchmarks")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
