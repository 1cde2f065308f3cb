"""Cold start: how long the first ``import sb3_ertsq`` and the first ``learn()`` take, with and without compiled kernels.

The package's kernels are compiled by numba on first use and cached in a folder keyed by the package's sources
(``sb3_ertsq/core/numba_cache.py``): the first run after installing or editing the package compiles (cold), later
runs load the compiled code (warm). Each case runs in a fresh Python process: ``import sb3_ertsq``, build the
algorithm on ``MountainCarEnv-v0`` and ``learn(1000)``; cold runs get an empty cache folder of their own. The
"after compile" column is a fresh process after ``sb3-ertsq compile`` (what ``make install`` runs) filled an empty
folder; that command's own time is given below the table. ``--against COMMIT`` measures that commit too, in a
worktree, the two commits alternating case by case.

    python benchmarks/bench_cold_start.py                   # writes its section of docs/benchmarks.md
    python benchmarks/bench_cold_start.py --against e5c27d9 # and that commit's figures beside these
    python benchmarks/bench_cold_start.py --quick           # QLearning only, once; prints only
    python benchmarks/bench_cold_start.py --profile ertsq   # where one cold first learn() spends its compiling
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from compare_commits import checkout

from sb3_ertsq.experiment import ALGORITHMS
from sb3_ertsq.experiment.provenance import git_commit, machine
from sb3_ertsq.experiment.report import update_section

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUTPUT = ROOT / "docs" / "benchmarks.md"
PROBE = """
import json, sys, time
start = time.perf_counter()
import sb3_ertsq
from sb3_ertsq.experiment import ALGORITHMS
imported = time.perf_counter()
model = ALGORITHMS[sys.argv[1]]("MountainCarEnv-v0", seed=0)
model.learn(1000)
print(json.dumps({"import": imported - start, "first_learn": time.perf_counter() - imported}))
"""

# One cold first learn() with numba's compile events timed: per function compiled, its own time (callees' excluded).
PROFILE = """
import json, sys, time
from collections import defaultdict
from numba.core import event
import sb3_ertsq
from sb3_ertsq.experiment import ALGORITHMS
stack, own, count, llvm = [], defaultdict(float), defaultdict(int), [0.0]
class Compile(event.Listener):
    def on_start(self, ev):
        stack.append([time.perf_counter(), 0.0])
    def on_end(self, ev):
        began, in_callees = stack.pop()
        spent = time.perf_counter() - began
        if stack:
            stack[-1][1] += spent
        func = ev.data["dispatcher"].py_func
        name = f"{func.__module__}.{func.__qualname__}"
        own[name] += spent - in_callees
        count[name] += 1
class Llvm(event.Listener):
    def on_start(self, ev):
        self.began = time.perf_counter()
    def on_end(self, ev):
        llvm[0] += time.perf_counter() - self.began
event.register("numba:compile", Compile())
event.register("numba:llvm_lock", Llvm())
start = time.perf_counter()
ALGORITHMS[sys.argv[1]]("MountainCarEnv-v0", seed=0).learn(1000)
print(json.dumps({"total": time.perf_counter() - start, "llvm": llvm[0], "own": own, "count": count}))
"""


def profile(algo: str) -> str:
    """Where one cold first ``learn(1000)`` of ``algo`` spends its compiling: the costliest functions, as a table."""
    with tempfile.TemporaryDirectory(prefix="sb3_ertsq-profile-") as folder:
        report = json.loads(_run(ROOT, ["-c", PROFILE, algo], Path(folder)).strip().splitlines()[-1])
    ranked = sorted(report["own"].items(), key=lambda item: -item[1])
    lines = [
        f"`{ALGORITHMS[algo].__name__}`: build and first `learn(1000)` {report['total']:.2f} s cold, of which LLVM "
        f"{report['llvm']:.2f} s; {sum(report['count'].values())} compilations of {len(ranked)} functions.",
        "",
        "| function compiled | times | own seconds (callees excluded) |",
        "|---|---|---|",
    ]
    lines += [f"| `{name}` | {report['count'][name]} | {seconds:.2f} |" for name, seconds in ranked[:15]]
    return "\n".join(lines)


def _run(tree: Path, args: list[str], cache: Path) -> str:
    env = {**os.environ, "PYTHONPATH": str(tree), "SB3_ERTSQ_CACHE_DIR": str(cache)}
    result = subprocess.run(
        [sys.executable, *args], cwd=tree, env=env, capture_output=True, text=True, timeout=900, check=True
    )
    return result.stdout


def probe(tree: Path, algo: str, cache: Path) -> dict[str, float]:
    """Seconds to import the package and to build and ``learn(1000)`` once, in a fresh process of ``tree``."""
    times: dict[str, float] = json.loads(_run(tree, ["-c", PROBE, algo], cache).strip().splitlines()[-1])
    return times


def precompile(tree: Path, cache: Path) -> float:
    """Seconds ``sb3-ertsq compile`` takes into the empty ``cache``, in a fresh process of ``tree``."""
    start = time.perf_counter()
    _run(tree, ["-m", "sb3_ertsq.cli", "compile"], cache)
    return time.perf_counter() - start


KEYS = ("cold import", "cold first learn", "warm import", "warm first learn", "first learn after compile")


def measure(trees: dict[str, Path], algos: list[str], repeats: int) -> tuple[dict, dict[str, list[float]]]:
    """{(label, algo): {KEYS[i]: [seconds per repeat]}}, and {label: [seconds of sb3-ertsq compile per repeat]}.

    A tree without ``sb3-ertsq compile`` (an earlier commit) gets no "after compile" figures.
    """
    results: dict[tuple[str, str], dict[str, list[float]]] = {}
    compile_times: dict[str, list[float]] = {}
    for repeat in range(repeats):
        with tempfile.TemporaryDirectory(prefix="sb3_ertsq-cold-") as folder:
            for label, tree in trees.items():
                if (tree / "sb3_ertsq" / "common" / "precompile.py").exists():
                    compile_times.setdefault(label, []).append(precompile(tree, Path(folder) / f"compiled-{label}"))
                    print(f"{label}: sb3-ertsq compile {compile_times[label][-1]:.1f} s", flush=True)
            for algo in algos:
                # the commits alternate, and swap order every repeat, so that a slow spell hits both alike
                for label in list(trees) if repeat % 2 == 0 else list(trees)[::-1]:
                    tree = trees[label]
                    times = results.setdefault((label, algo), {key: [] for key in KEYS})
                    cache = Path(folder) / f"{label}-{algo}"
                    cold, warm = probe(tree, algo, cache), probe(tree, algo, cache)
                    times["cold import"].append(cold["import"])
                    times["cold first learn"].append(cold["first_learn"])
                    times["warm import"].append(warm["import"])
                    times["warm first learn"].append(warm["first_learn"])
                    line = (
                        f"{label} {algo}: cold {cold['import']:.2f} + {cold['first_learn']:.2f} s, "
                        f"warm {warm['import']:.2f} + {warm['first_learn']:.2f} s"
                    )
                    if label in compile_times:
                        after = probe(tree, algo, Path(folder) / f"compiled-{label}")
                        times["first learn after compile"].append(after["first_learn"])
                        line += f", after compile {after['first_learn']:.2f} s"
                    print(line, flush=True)
    return results, compile_times


def _median(values: list[float]) -> str:
    return f"{statistics.median(values):.2f}" if values else "–"


def markdown(
    results: dict[tuple[str, str], dict[str, list[float]]],
    compile_times: dict[str, list[float]],
    commits: dict[str, str],
    command: str,
    repeats: int,
) -> str:
    info = machine()
    lines = [
        "## Cold start: the first import and the first `learn()`",
        "",
        f"Written by `benchmarks/bench_cold_start.py` (`{command}`), {info['date']}, {info['cpu']} "
        f"({info['usable_cores']} usable cores). Median of {repeats} fresh processes per cell, seconds; "
        + ", ".join(f"{label}: commit {commit}" for label, commit in commits.items())
        + ".",
        "",
        "| algorithm | commit | import, cold | first `learn(1000)`, cold (compiling) | import, warm | first `learn(1000)`, "
        "warm | first `learn(1000)` after `sb3-ertsq compile` |",
        "|---|---|---|---|---|---|---|",
    ]
    for (label, algo), times in results.items():
        cells = [_median(times[key]) for key in KEYS]
        lines.append(f"| `{ALGORITHMS[algo].__name__}` | {commits[label]} | " + " | ".join(cells) + " |")
    lines += [""]
    for label, seconds in compile_times.items():
        lines.append(
            f"`sb3-ertsq compile` into an empty folder (commit {commits[label]}: every algorithm and planner mode on both "
            f"built-in envs, and MountainCar-v0 through the gymnasium fast path): {_median(seconds)} s."
        )
    lines += [
        "",
        "Cold: an empty cache folder, so numba compiles every kernel the algorithm runs (the first run after installing "
        "or editing the package). Warm: the same folder again, so the compiled kernels are loaded. Each algorithm starts "
        "from an empty folder, so kernels shared between algorithms are compiled once per row. After compile: a fresh "
        "process using the folder that `sb3-ertsq compile` filled, as after `make install`.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="fresh processes per cell")
    parser.add_argument("--quick", action="store_true", help="QLearning only, once; writes nothing unless --output")
    parser.add_argument("--against", default=None, help="also measure this earlier commit, in a worktree")
    parser.add_argument("--output", type=Path, default=None, help="the page to write the section to")
    parser.add_argument("--profile", choices=list(ALGORITHMS), default=None, help="only profile one cold learn(); prints")
    args = parser.parse_args(argv)
    if args.profile is not None:
        info = machine()
        command = " ".join(["python benchmarks/bench_cold_start.py", *(argv if argv is not None else sys.argv[1:])])
        text = (
            f"## Cold start: where the compiling goes\n\nWritten by `{command}`, commit {git_commit()}, {info['date']}, "
            f"{info['cpu']}. numba's compile events of one cold first `learn(1000)` in a fresh process; a function's own "
            f"time leaves out the functions it calls, which are compiled first and counted on their own rows.\n\n"
            + profile(args.profile)
        )
        print(text)
        if args.output is not None:
            update_section(args.output, f"cold-start-profile-{args.profile}", text, title="Benchmarks")
        return 0
    algos, repeats = (["qlearning"], 1) if args.quick else (list(ALGORITHMS), args.repeats)
    commits = {"this": git_commit()}
    with tempfile.TemporaryDirectory(prefix="sb3_ertsq-against-") as scratch:
        trees = {"this": ROOT}
        if args.against is not None:
            trees = {"before": checkout(args.against, Path(scratch) / "before"), "this": ROOT}
            commits = {"before": args.against, **commits}
        try:
            results, compile_times = measure(trees, algos, repeats)
        finally:
            if "before" in trees:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(trees["before"])], check=False)
    command = " ".join(["python benchmarks/bench_cold_start.py", *(argv if argv is not None else sys.argv[1:])])
    text = markdown(results, compile_times, commits, command, repeats)
    print(text)
    output = args.output if args.output is not None else (None if args.quick else DEFAULT_OUTPUT)
    if output is not None:
        update_section(output, "cold-start", text, title="Benchmarks")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
