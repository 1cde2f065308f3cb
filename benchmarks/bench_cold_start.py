"""Cold start: how long the first ``import sb3_ertsq`` and the first ``learn()`` take, with and without compiled kernels.

The package's kernels are compiled by numba on first use and cached in a folder keyed by the package's sources
(``sb3_ertsq/common/numba_cache.py``): the first run after installing or editing the package compiles (cold), later
runs load the compiled code (warm). Each case runs in a fresh Python process: ``import sb3_ertsq``, build the
algorithm on ``MountainCarEnv-v0`` and ``learn(1000)``; cold runs get an empty cache folder of their own.

    python benchmarks/bench_cold_start.py                   # writes its section of docs/benchmarks.md
    python benchmarks/bench_cold_start.py --quick           # QLearning only, once; prints only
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


def probe(algo: str, cache: Path) -> dict[str, float]:
    """Seconds to import the package and to build and ``learn(1000)`` once, in a fresh process using ``cache``."""
    env = {**os.environ, "SB3_ERTSQ_CACHE_DIR": str(cache)}
    result = subprocess.run(
        [sys.executable, "-c", PROBE, algo], env=env, capture_output=True, text=True, timeout=900, check=True
    )
    times: dict[str, float] = json.loads(result.stdout.strip().splitlines()[-1])
    return times


def measure(algos: list[str], repeats: int) -> dict[str, dict[str, list[float]]]:
    """{algo: {"cold import", "cold first learn", "warm import", "warm first learn": [seconds per repeat]}}."""
    results: dict[str, dict[str, list[float]]] = {}
    for algo in algos:
        times: dict[str, list[float]] = {"cold import": [], "cold first learn": [], "warm import": [], "warm first learn": []}
        for _ in range(repeats):
            with tempfile.TemporaryDirectory(prefix="sb3_ertsq-cold-") as folder:
                cold = probe(algo, Path(folder))
                warm = probe(algo, Path(folder))
            times["cold import"].append(cold["import"])
            times["cold first learn"].append(cold["first_learn"])
            times["warm import"].append(warm["import"])
            times["warm first learn"].append(warm["first_learn"])
            print(f"{algo}: cold {cold['import']:.2f} + {cold['first_learn']:.2f} s, warm {warm['import']:.2f} + "
                  f"{warm['first_learn']:.2f} s", flush=True)  # fmt: skip
        results[algo] = times
    return results


def markdown(results: dict[str, dict[str, list[float]]], command: str, repeats: int) -> str:
    info = machine()
    lines = [
        "## Cold start: the first import and the first `learn()`",
        "",
        f"Written by `benchmarks/bench_cold_start.py` (`{command}`), commit {git_commit()}, {info['date']}, "
        f"{info['cpu']} ({info['usable_cores']} usable cores). Median of {repeats} fresh processes per cell, seconds.",
        "",
        "| algorithm | import, cold | first `learn(1000)`, cold (compiling) | import, warm | first `learn(1000)`, warm |",
        "|---|---|---|---|---|",
    ]
    for algo, times in results.items():
        cells = [f"{statistics.median(times[key]):.2f}" for key in times]
        lines.append(f"| `{ALGORITHMS[algo].__name__}` | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Cold: an empty cache folder, so numba compiles every kernel the algorithm runs (the first run after installing "
        "or editing the package). Warm: the same folder again, so the compiled kernels are loaded. Each algorithm starts "
        "from an empty folder, so kernels shared between algorithms are compiled once per row.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="fresh processes per cell")
    parser.add_argument("--quick", action="store_true", help="QLearning only, once; writes nothing unless --output")
    parser.add_argument("--output", type=Path, default=None, help="the page to write the section to")
    args = parser.parse_args(argv)
    algos, repeats = (["qlearning"], 1) if args.quick else (list(ALGORITHMS), args.repeats)
    results = measure(algos, repeats)
    text = markdown(results, " ".join(["python benchmarks/bench_cold_start.py", *(argv or sys.argv[1:])]), repeats)
    print(text)
    output = args.output if args.output is not None else (None if args.quick else DEFAULT_OUTPUT)
    if output is not None:
        update_section(output, "cold-start", text, title="Benchmarks")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
