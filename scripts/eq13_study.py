"""Does eq. 13 matter? ERTS-Q under each reading of eq. 13 against tree-based Dyna-Q, and every method on three grids.

Part ``readings``: ERTSQ with the paper's settings (Tables I and III, ``sb3_ertsq/hyperparams/ertsq.yml``) and one
reading of eq. 13 changed at a time (``ERTSQ(delta_q=..., planning_counts=..., exploration_log=...,
delta_q_scale=...)``, λ over eq. 13's range [0, 0.5) and Table III's 0.9, ν over [0, 1)), beside TreeDynaQ (the same
tree with uniformly random planning actions: the only difference is eq. 13), on both envs, with the paper's
protocol (40 rounds; episodes until the 40-round mean episode length falls to 600 / 1000 steps, 95% bootstrap CI).

Part ``grids``: every method of docs/results.md on three grids of discrete(·) (20x20, 40x40, 80x80 for the mountain
car; 30x30, 60x60, 120x120 for the maze), the paper's settings otherwise. The tree methods' σ²_sth is the paper's,
converted to fractions of the range (``state_variance_units="range"``), so that their trees are the same on every
grid and only the Q-table's resolution changes (at the paper's grid this gives the paper's runs episode for
episode: docs/classic-control.md, issue 14).

    python scripts/eq13_study.py                  # both parts, writes docs/study.md, docs/study.json, docs/img/
    python scripts/eq13_study.py --only readings
    python scripts/eq13_study.py --quick          # 2 rounds of a few episodes, to a temporary folder
    python scripts/eq13_study.py --from-json docs/study.json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reproduce_paper import ENV_NAMES, METHODS, machine

from sb3_ertsq.experiment import PAPER_PROTOCOL, paper_hyperparams
from sb3_ertsq.experiment.protocol import bootstrap_episodes_to_threshold, parallel_map, run_round_job
from sb3_ertsq.experiment.provenance import git_commit

ROOT = Path(__file__).resolve().parents[1]
ENVS = ("MountainCarEnv-v0", "MazeEnv-v0")
PARTS = ("readings", "grids")
FORMAT_VERSION = 1
N_BOOTSTRAP = 2000
QUICK_EPISODES = {"MountainCarEnv-v0": 4, "MazeEnv-v0": 3}
# The paper's grid per env and the study's three (half, the paper's, double)
PAPER_BINS = {"MountainCarEnv-v0": 40, "MazeEnv-v0": 60}
GRIDS = {env_id: (bins // 2, bins, bins * 2) for env_id, bins in PAPER_BINS.items()}
# The paper's results table (Figs. 9 and 12): episodes to threshold
PAPER_EPISODES = {method.label: method.paper_episodes for method in METHODS}


@dataclass(frozen=True)
class Reading:
    """One row of the readings table: ERTSQ (or TreeDynaQ) with these overrides of the paper's settings."""

    label: str
    algo: str
    overrides: dict[str, Any]
    what: str


READINGS = (
    Reading("ERTSQ (as on main)", "ertsq", {}, "ΔQ = |δ| of the pair's latest update; C per leaf; log C; |ΔQ| absolute"),
    Reading("ΔQ accumulated", "ertsq", {"delta_q": "accumulated"}, "|δ| of real updates since the pair was last planned"),
    Reading("ΔQ predicted", "ertsq", {"delta_q": "predicted"}, "|δ| the tree's prediction for (i_t, a) would give now"),
    Reading("C per cell", "ertsq", {"planning_counts": "cell"}, "planning counts per cell of discrete(·), not per leaf"),
    Reading("log(1 + C)", "ertsq", {"exploration_log": "log1p"}, "a bonus from the first planning update on"),
    Reading("|ΔQ| relative", "ertsq", {"delta_q_scale": "relative"}, "|ΔQ(s, a)| / max_b |ΔQ(s, b)|"),
    *(Reading(f"λ = {lam:g}", "ertsq", {"exploration_weight": lam}, "") for lam in (0.0, 0.1, 0.3, 0.45, 0.9)),
    *(Reading(f"ν = {nu:g}", "ertsq", {"unvisited_count": nu}, "") for nu in (0.0, 0.25, 0.75, 0.99)),
    Reading("TreeDynaQ", "treedynaq", {}, "the same tree, uniformly random planning actions (no eq. 13)"),
)


def grid_overrides(algo: str, env_id: str, bins: int) -> dict[str, Any]:
    """The paper's settings on a ``bins`` x ``bins`` grid; the tree's σ²_sth in ranges, so the tree does not move."""
    overrides: dict[str, Any] = {"bins": [bins, bins]}
    if algo in ("treedynaq", "ertsq", "prioritizedertsq"):
        cells = paper_hyperparams(algo, env_id)["state_variance_threshold"]
        overrides |= {"state_variance_threshold": cells / PAPER_BINS[env_id] ** 2, "state_variance_units": "range"}
    return overrides


def run_key(env_id: str, algo: str, overrides: dict[str, Any]) -> str:
    return " ".join([env_id, algo, *(f"{k}={v}" for k, v in sorted(overrides.items()))])


def planned_runs(parts: list[str], envs: list[str]) -> dict[str, tuple[str, str, dict[str, Any]]]:
    """Every distinct (env, algo, overrides) the parts need; rows with the same settings share a run."""
    runs: dict[str, tuple[str, str, dict[str, Any]]] = {}
    for env_id in envs:
        paper = paper_hyperparams("ertsq", env_id)
        if "readings" in parts:
            for reading in READINGS:
                # λ or ν equal to the paper's value is the first row's run
                same = all(paper.get(k) == v for k, v in reading.overrides.items())
                overrides = {} if same and reading.algo == "ertsq" else reading.overrides
                runs.setdefault(run_key(env_id, reading.algo, overrides), (env_id, reading.algo, overrides))
        if "grids" in parts:
            for method in METHODS:
                for bins in GRIDS[env_id]:
                    overrides = {**method.overrides, **grid_overrides(method.algo, env_id, bins)}
                    runs.setdefault(run_key(env_id, method.algo, overrides), (env_id, method.algo, overrides))
    return runs


def reading_key(env_id: str, reading: Reading) -> str:
    paper = paper_hyperparams("ertsq", env_id)
    same = reading.algo == "ertsq" and all(paper.get(k) == v for k, v in reading.overrides.items())
    return run_key(env_id, reading.algo, {} if same else reading.overrides)


def _timed(job: Any) -> tuple[Any, float]:
    start = time.perf_counter()
    result = run_round_job(job)
    return result, time.perf_counter() - start


def run_all(args: argparse.Namespace, parts: list[str], envs: list[str]) -> dict[str, Any]:
    runs = planned_runs(parts, envs)
    episodes = {env_id: QUICK_EPISODES[env_id] if args.quick else PAPER_PROTOCOL[env_id].episodes for env_id in envs}
    jobs, owners = [], []
    # the maze first (its rounds are the longest), so the pool ends together
    for key, (env_id, algo, overrides) in sorted(runs.items(), key=lambda item: item[1][0] != "MazeEnv-v0"):
        settings = paper_hyperparams(algo, env_id, overrides)
        for k in range(args.rounds):
            jobs.append((algo, env_id, settings, episodes[env_id], args.seed + k, PAPER_PROTOCOL[env_id].max_episode_steps))
            owners.append(key)
    started = time.perf_counter()
    done: dict[str, int] = {}

    def report(index: int, outcome: tuple[Any, float]) -> None:
        done[owners[index]] = done.get(owners[index], 0) + 1
        if done[owners[index]] == args.rounds:
            print(f"[{time.perf_counter() - started:7.1f} s] done: {owners[index]}", flush=True)

    outcomes = parallel_map(_timed, jobs, args.workers, on_result=report)
    raw: dict[str, Any] = {
        "format": FORMAT_VERSION,
        "parts": parts,
        "envs": envs,
        "rounds": args.rounds,
        "episodes": episodes,
        "seed": args.seed,
        "workers": args.workers,
        "quick": args.quick,
        "command": " ".join(["python", "scripts/eq13_study.py", *sys.argv[1:]]),
        "commit": git_commit(),
        "wall_seconds": time.perf_counter() - started,
        "machine": machine(),
        "runs": {},
    }
    for key, (env_id, algo, overrides) in runs.items():
        mine = [outcome for outcome, owner in zip(outcomes, owners, strict=True) if owner == key]
        raw["runs"][key] = {
            "env": env_id,
            "algo": algo,
            "overrides": overrides,
            "compute_seconds": sum(seconds for _, seconds in mine),
            "lengths": [result.lengths.astype(int).tolist() for result, _ in mine],
        }
    return raw


# --------------------------------------------------------------------------------------------------- summaries
def threshold_of(raw: dict[str, Any], key: str) -> tuple[float, float, float, int] | None:
    run = raw["runs"].get(key)
    if run is None:
        return None
    lengths = np.asarray(run["lengths"], dtype=np.float64)
    point, low, high = bootstrap_episodes_to_threshold(lengths, PAPER_PROTOCOL[run["env"]].threshold, N_BOOTSTRAP)
    return point, low, high, lengths.shape[1]


def escape(text: str) -> str:
    """A table cell's text with its pipes escaped (|δ| would end the cell)."""
    return text.replace("|", "\\|")


def show(value: float, n: int) -> str:
    return f"> {n}" if value > n else f"{value:.0f}"


def cell(result: tuple[float, float, float, int] | None) -> str:
    if result is None:
        return "not run"
    point, low, high, n = result
    return f"**{show(point, n)}** [{show(low, n)}, {show(high, n)}]"


def compare(result: tuple[float, float, float, int], reference: tuple[float, float, float, int]) -> str:
    """'fewer' / 'more' when the 95% intervals do not overlap, else 'overlap'."""
    if result[2] < reference[1]:
        return "fewer"
    if result[1] > reference[2]:
        return "more"
    return "overlap"


def readings_table(raw: dict[str, Any]) -> tuple[str, dict[str, str]]:
    envs = [env_id for env_id in ENVS if env_id in raw["envs"]]
    head = ["reading", "what"]
    for env_id in envs:
        head += [f"{ENV_NAMES[env_id]} [95% CI]", "vs TreeDynaQ"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    verdicts: dict[str, str] = {}
    beats: dict[str, list[str]] = {env_id: [] for env_id in envs}
    for reading in READINGS:
        cells = [escape(reading.label), escape(reading.what)]
        for env_id in envs:
            result = threshold_of(raw, reading_key(env_id, reading))
            reference = threshold_of(raw, run_key(env_id, "treedynaq", {}))
            cells.append(cell(result))
            if result is None or reference is None or reading.algo == "treedynaq":
                cells.append("–")
                continue
            verdict = compare(result, reference)
            cells.append(verdict)
            if verdict == "fewer":
                beats[env_id].append(reading.label)
        lines.append("| " + " | ".join(cells) + " |")
    paper = ["the paper (Figs. 9, 12)", "ERTS-Q; tree-based Dyna-Q"]
    for env_id in envs:
        paper += [f"{PAPER_EPISODES['ERTSQ'][env_id]:g}; {PAPER_EPISODES['TreeDynaQ'][env_id]:g}", ""]
    lines.append("| " + " | ".join(paper) + " |")
    for env_id in envs:
        verdicts[env_id] = ", ".join(beats[env_id]) if beats[env_id] else "none"
    return "\n".join(lines), verdicts


def grids_table(raw: dict[str, Any], env_id: str) -> str:
    grids = GRIDS[env_id]
    head = ["method", *(f"{b}x{b}" + (" (the paper's)" if b == PAPER_BINS[env_id] else "") for b in grids), "paper"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for method in METHODS:
        cells = [f"`{method.label}`"]
        for bins in grids:
            overrides = {**method.overrides, **grid_overrides(method.algo, env_id, bins)}
            cells.append(cell(threshold_of(raw, run_key(env_id, method.algo, overrides))))
        paper = method.paper_episodes.get(env_id)
        cells.append("–" if paper is None else f"{paper:g}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def ranking(raw: dict[str, Any], env_id: str, bins: int) -> list[str]:
    """The methods ordered by episodes to threshold on one grid (ties by label)."""
    scored = []
    for method in METHODS:
        overrides = {**method.overrides, **grid_overrides(method.algo, env_id, bins)}
        result = threshold_of(raw, run_key(env_id, method.algo, overrides))
        if result is not None:
            scored.append((result[0], method.label))
    return [label for _, label in sorted(scored)]


def plot_readings(raw: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = [env_id for env_id in ENVS if env_id in raw["envs"]]
    figure, axes = plt.subplots(1, len(envs), figsize=(6 * len(envs), 6), squeeze=False)
    for axis, env_id in zip(axes[0], envs, strict=True):
        labels, points, lows, highs = [], [], [], []
        for reading in READINGS:
            result = threshold_of(raw, reading_key(env_id, reading))
            if result is None:
                continue
            labels.append(reading.label)
            points.append(result[0])
            lows.append(result[0] - result[1])
            highs.append(result[2] - result[0])
        y = np.arange(len(labels))
        colors = ["tab:orange" if label == "TreeDynaQ" else "tab:blue" for label in labels]
        axis.barh(y, points, xerr=[lows, highs], color=colors, capsize=3)
        axis.set_yticks(y, labels)
        axis.invert_yaxis()
        axis.set_xlabel(f"episodes until the mean length <= {PAPER_PROTOCOL[env_id].threshold:g} steps (95% CI)")
        axis.set_title(ENV_NAMES[env_id])
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)


def render(raw: dict[str, Any], output_dir: Path) -> Path:
    info = raw["machine"]
    lines = [
        "# Does eq. 13 matter? The readings of eq. 13, and the grid",
        "",
        f"Generated by `{raw['command']}` (commit {raw['commit']}) on {info.get('cpu')} "
        f"({info.get('usable_cores')} usable cores), Python {info.get('python')}: {raw['rounds']} rounds per row, "
        f"{len(raw['runs'])} runs in {raw['wall_seconds'] / 60:.1f} min with {raw['workers']} workers"
        f"{' (quick mode: not the study)' if raw['quick'] else ''}. Each cell: episodes until the {raw['rounds']}-round "
        "mean episode length falls to 600 steps (mountain car) / 1000 steps (maze), with a 95% percentile-bootstrap "
        "interval over rounds (docs/results.md says how); '> E' means not within the E episodes run. Raw results: "
        "`docs/study.json`.",
        "",
        "<!-- discussion: written by hand, kept when the script rewrites this file -->",
        "<!-- end of discussion -->",
        "",
    ]
    if "readings" in raw["parts"]:
        table, verdicts = readings_table(raw)
        lines += [
            "## The readings of eq. 13",
            "",
            "ERTSQ with the paper's settings (Tables I and III) and one reading changed per row; TreeDynaQ is the same "
            "tree with uniformly random planning actions. 'vs TreeDynaQ': 'fewer' / 'more' episodes when the two "
            "95% intervals do not overlap, else 'overlap'. λ and ν rows replace the env's value (Table I: λ 0.3; "
            "Table III: λ 0.9; ν 0.5 in both); the row equal to the env's value is the first row's run.",
            "",
            table,
            "",
            "![episodes to threshold per reading](img/study_readings.png)",
            "",
        ]
        for env_id in [env_id for env_id in ENVS if env_id in raw["envs"]]:
            lines.append(
                f"- **{ENV_NAMES[env_id]}**: readings of eq. 13 that need fewer episodes than random planning actions, "
                f"with non-overlapping intervals: {verdicts[env_id]}."
            )
        lines.append("")
        plot_readings(raw, output_dir / "img" / "study_readings.png")
    if "grids" in raw["parts"]:
        lines += [
            "## Grid sensitivity",
            "",
            "Every method of docs/results.md on three grids of discrete(·), the paper's settings otherwise; the tree "
            "methods' σ²_sth is the paper's in fractions of the range, so their trees are the same on every grid.",
            "",
        ]
        for env_id in [env_id for env_id in ENVS if env_id in raw["envs"]]:
            lines += [f"### {ENV_NAMES[env_id]}", "", grids_table(raw, env_id), ""]
            for bins in GRIDS[env_id]:
                lines.append(f"- {bins}x{bins}: fastest first: {', '.join(ranking(raw, env_id, bins))}")
            lines.append("")
    lines += ["## Compute", "", "| run | rounds × episodes | compute (s, summed over rounds) |", "|---|---|---|"]
    for key, run in raw["runs"].items():
        lengths = np.asarray(run["lengths"])
        lines.append(f"| `{key}` | {lengths.shape[0]} × {lengths.shape[1]} | {run['compute_seconds']:.1f} |")
    path = output_dir / "study.md"
    text = "\n".join(lines) + "\n"
    if path.exists():  # keep the hand-written discussion
        old = path.read_text()
        begin, end = (
            "<!-- discussion: written by hand, kept when the script rewrites this file -->",
            "<!-- end of discussion -->",
        )
        if begin in old and end in old:
            discussion = old.split(begin, 1)[1].split(end, 1)[0]
            text = text.replace(begin + "\n" + end, begin + discussion + end)
    path.write_text(text)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=40, help="rounds (seeds) per row (the paper: 40)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--only", nargs="+", choices=PARTS, default=list(PARTS))
    parser.add_argument("--envs", nargs="+", choices=ENVS, default=list(ENVS))
    parser.add_argument("--seed", type=int, default=0, help="seed of the first round")
    parser.add_argument("--output-dir", type=Path, default=None, help="default docs/ (--quick: a temporary folder)")
    parser.add_argument("--from-json", type=Path, default=None, help="re-render from a study.json")
    parser.add_argument("--quick", action="store_true", help="2 rounds of a few episodes")
    args = parser.parse_args(argv)
    if args.quick:
        args.rounds = 2
    output_dir = args.output_dir or (Path(tempfile.mkdtemp(prefix="eq13_study_")) if args.quick else ROOT / "docs")
    output_dir.mkdir(parents=True, exist_ok=True)
    if args.from_json is not None:
        raw = json.loads(args.from_json.read_text())
        if raw.get("format") != FORMAT_VERSION:
            raise SystemExit(f"{args.from_json}: not a study file of format {FORMAT_VERSION}")
    else:
        parts = [part for part in PARTS if part in args.only]
        raw = run_all(args, parts, [env_id for env_id in ENVS if env_id in args.envs])
        (output_dir / "study.json").write_text(json.dumps(raw, separators=(",", ":")) + "\n")
    path = render(raw, output_dir)
    print(f"wall time {raw['wall_seconds']:.1f} s; wrote {path}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
