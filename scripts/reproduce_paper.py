"""Reproduce the paper's experiments (section 4) next to its numbers: Figs. 9, 11, 12 and Tables II, IV, with 95% CIs.

Parts (``--only`` picks some):

* ``methods`` — Figs. 9 and 12 and the results table: the six methods (Q-learning, Q-learning with experience replay
  by time and by reward, Dyna-Q, tree-based Dyna-Q, ERTS-Q) on both envs under the paper's protocol (mountain car:
  40 rounds x 200 episodes, <= 2000 steps, threshold 600; maze: 40 rounds x 500 episodes, <= 5000 steps, threshold
  1000): episodes until the round-averaged episode length falls to the threshold, with a 95% bootstrap interval.
* ``split-rules`` — Tables II and IV: ERTS-Q with the AOM, MOR and USS split rules: leaves at the end of the rounds
  and episodes until the average falls to 700 (mountain car) / 1000 (maze) steps.
* ``partitions`` — Fig. 11: the maze partition of each split rule after one round.

The rounds are the runs of ``experiments/paper.yml`` (settings: ``sb3_ertsq/hyperparams/<algo>.yml``; round k of
every method uses seed 120 + k, since seeds 0-39 chose ERTS-Q's reading of eq. 13), run by the experiment engine
(``sb3-ertsq experiment run``: one record per round in ``--records``, default ``experiments/results/paper``, so a
stopped run resumes and a finished round never runs again); its paired report goes to
``<output-dir>/reports/paper.md``. The per-episode lengths also go to
``<output-dir>/results.json``; ``--from-json`` re-renders this page's tables and figures from it.

    python scripts/reproduce_paper.py                       # the full protocol: writes docs/results.md, docs/img/*
    python scripts/reproduce_paper.py --rounds 10 --episodes-scale 0.5 --output-dir /tmp/repro
    python scripts/reproduce_paper.py --only split-rules partitions --envs MazeEnv-v0 --output-dir /tmp/repro
    python scripts/reproduce_paper.py --from-json docs/results.json --output-dir docs   # re-render only
    python scripts/reproduce_paper.py --quick                # smoke run into a temporary folder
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
import yaml

from sb3_ertsq import ERTSQ
from sb3_ertsq.experiment import ALGORITHMS, PAPER_PROTOCOL, paper_hyperparams
from sb3_ertsq.experiment.engine import ExperimentSpec, parse_spec, read_records, run_experiment
from sb3_ertsq.experiment.engine.analysis import report_experiment
from sb3_ertsq.experiment.protocol import (
    EpisodeRecorder,
    bootstrap_episodes_to_threshold,
    mean_curve_with_ci,
    parallel_map,
)
from sb3_ertsq.experiment.provenance import machine as machine_info
from sb3_ertsq.version import __version__

ROOT = Path(__file__).resolve().parents[1]
PAPER_SPEC = ROOT / "experiments" / "paper.yml"
PAPER_RECORDS = ROOT / "experiments" / "results" / "paper"
PARTS = ("methods", "split-rules", "partitions")
ENVS = ("MountainCarEnv-v0", "MazeEnv-v0")
ENV_NAMES = {"MountainCarEnv-v0": "mountain car", "MazeEnv-v0": "maze"}
MAZE = "MazeEnv-v0"
FORMAT_VERSION = 1
N_BOOTSTRAP = 2000


@dataclass(frozen=True)
class Method:
    """One row of a table: a method (algo key of the YAMLs, overrides of its settings) and the paper's numbers."""

    label: str
    paper_name: str
    key: str  # the method of experiments/paper.yml
    algo: str
    overrides: dict[str, Any]
    paper_episodes: dict[str, float]
    paper_leaves: dict[str, float] | None = None


# Figs. 9 and 12 (section 4.1 and 4.2 text): episodes until the 40-round average falls to 600 / 1000 steps.
METHODS = (
    Method("QLearning", "Q-learning", "qlearning", "qlearning", {}, {"MountainCarEnv-v0": 74, MAZE: 465}),
    Method(
        "ERQLearning (time)",
        "Q-learning + ER by time",
        "erqlearning-time",
        "erqlearning",
        {"replacement": "time"},
        {"MountainCarEnv-v0": 49, MAZE: 54},
    ),
    Method(
        "ERQLearning (reward)",
        "Q-learning + ER by reward",
        "erqlearning-reward",
        "erqlearning",
        {"replacement": "reward"},
        {"MountainCarEnv-v0": 58, MAZE: 84},
    ),
    Method("DynaQ", "Dyna-Q", "dynaq", "dynaq", {}, {"MountainCarEnv-v0": 43, MAZE: 54}),
    Method("TreeDynaQ", "tree-based Dyna-Q", "treedynaq", "treedynaq", {}, {"MountainCarEnv-v0": 19, MAZE: 40}),
    Method("ERTSQ", "ERTS-Q", "ertsq", "ertsq", {"split_rule": "aom"}, {"MountainCarEnv-v0": 16, MAZE: 25}),
    # the paper's future work (section 5), not in its tables: docs/prioritized-sweeping.md
    Method("PrioritizedERTSQ", "prioritized sweeping on the tree (ours)", "prioritizedertsq", "prioritizedertsq", {}, {}),
)
# Tables II and IV: average leaves at the end of the rounds, episodes until the average falls to 700 / 1000 steps.
SPLIT_RULES = (
    Method(
        "AOM",
        "average of means (eq. 7)",
        "ertsq",
        "ertsq",
        {"split_rule": "aom"},
        {"MountainCarEnv-v0": 14, MAZE: 23},
        {"MountainCarEnv-v0": 69.725, MAZE: 441.77},
    ),
    Method(
        "MOR",
        "mean of range (eq. 19)",
        "ertsq-mor",
        "ertsq",
        {"split_rule": "mor"},
        {"MountainCarEnv-v0": 14, MAZE: 24},
        {"MountainCarEnv-v0": 115.925, MAZE: 609.85},
    ),
    Method(
        "USS",
        "uniform splitting of samples (eq. 20)",
        "ertsq-uss",
        "ertsq",
        {"split_rule": "uss"},
        {"MountainCarEnv-v0": 15, MAZE: 24},
        {"MountainCarEnv-v0": 110.8, MAZE: 686.07},
    ),
)
SPLIT_THRESHOLD = {"MountainCarEnv-v0": 700, MAZE: 1000}
FIGURE_FILES = {"MountainCarEnv-v0": ("fig9_mountain_car.png", "Fig. 9"), MAZE: ("fig12_maze.png", "Fig. 12")}
PARTITION_FILE = "fig11_partitions.png"
# Episodes shown in the zoomed panel of Figs. 9 and 12.
ZOOM_EPISODES = {"MountainCarEnv-v0": 60, MAZE: 100}
QUICK_EPISODES = {"MountainCarEnv-v0": 4, MAZE: 3}
DISCUSSION_BEGIN = "<!-- discussion: written by hand, kept when the script rewrites this file -->"
DISCUSSION_END = "<!-- end of discussion -->"


def run_key(env_id: str, method: Method) -> str:
    """The name of a (env, algo, overrides) run; rows with the same settings share one run (ERTS-Q = AOM)."""
    return " ".join([env_id, method.algo, *(f"{k}={v}" for k, v in sorted(method.overrides.items()))])


# ----------------------------------------------------------------------------------------------------- running


def _partition_round(split_rule: str, seed: int, episodes: int) -> dict[str, Any]:
    """One maze round of ERTS-Q with ``split_rule``; its tree's leaf boxes (Fig. 11)."""
    settings = paper_hyperparams("ertsq", MAZE, {"split_rule": split_rule})
    model = ERTSQ(MAZE, seed=seed, **settings)
    recorder = EpisodeRecorder(max_episodes=episodes)
    start = time.perf_counter()
    model.learn(episodes * PAPER_PROTOCOL[MAZE].max_episode_steps, callback=recorder, log_interval=None)
    tree = model.tree_model
    return {
        "split_rule": split_rule,
        "seed": seed,
        "episodes": len(recorder.lengths),
        "n_leaves": int(tree.n_leaves),
        "depth": int(tree.depth),
        "boxes": tree.partition_2d().tolist(),
        "compute_seconds": time.perf_counter() - start,
    }


def _partition_job(job: tuple[str, int, int]) -> dict[str, Any]:
    return _partition_round(*job)


def planned_methods(parts: list[str]) -> dict[str, Method]:
    """The spec's methods the parts need (ERTS-Q's row of the split rules is its AOM run)."""
    rows = (METHODS if "methods" in parts else ()) + (SPLIT_RULES if "split-rules" in parts else ())
    return {method.key: method for method in rows}


def paper_spec(args: argparse.Namespace, parts: list[str], envs: list[str]) -> ExperimentSpec:
    """experiments/paper.yml narrowed to the parts' methods, the envs and the first --rounds seeds (episodes scaled)."""
    text = PAPER_SPEC.read_text()
    content = yaml.safe_load(text)
    episodes = {env_id: episodes_for(env_id, args) for env_id in envs}
    if any(episodes[env_id] != content["envs"][env_id]["episodes"] for env_id in envs):
        # other budgets are another experiment: its spec (as the folder keeps it) says so
        for env_id, count in episodes.items():
            content["envs"][env_id]["episodes"] = count
        content["name"] = f"{content['name']}-episodes-{'-'.join(map(str, episodes.values()))}"
        text = yaml.safe_dump(content, sort_keys=False, allow_unicode=True)
    spec = parse_spec(text, str(PAPER_SPEC))
    if args.rounds > len(spec.seeds):
        raise SystemExit(f"--rounds: {PAPER_SPEC.name} has {len(spec.seeds)} seeds; at most that many rounds")
    return spec.narrowed(list(planned_methods(parts)), envs, args.rounds)


def run_all(args: argparse.Namespace, parts: list[str], envs: list[str], records: Path) -> dict[str, Any]:
    """The parts' rounds through the experiment engine (records in ``records``, resumed), the partitions after;
    the raw results as a JSON-ready dict."""
    methods = planned_methods(parts)
    started = time.perf_counter()
    raw: dict[str, Any] = {
        "format": FORMAT_VERSION,
        "parts": parts,
        "envs": envs,
        "rounds": args.rounds,
        "episodes": {env_id: episodes_for(env_id, args) for env_id in envs},
        "seed": 0,
        "workers": args.workers,
        "quick": args.quick,
        "command": command_line(),
        "records": str(records),
        "machine": machine(),
        "runs": {},
        "partitions": {},
    }
    if methods:
        spec = paper_spec(args, parts, envs)
        run_experiment(spec, records, workers=args.workers)
        recorded = read_records(records)
        raw["seed"] = spec.seeds[0]
        for env_id in envs:
            for key, method in methods.items():
                mine = [recorded[f"{env_id}/{key}/{seed}"] for seed in spec.seeds]
                raw["runs"][run_key(env_id, method)] = {
                    "env": env_id,
                    "algo": ALGORITHMS[method.algo].__name__,
                    "method": key,
                    "settings": mine[0]["settings"],
                    "seeds": list(spec.seeds),
                    "compute_seconds": sum(r["timings"]["learn_seconds"] for r in mine),
                    "lengths": [r["lengths"] for r in mine],
                    "extra": {"n_leaves": [r["extra"].get("n_leaves") for r in mine]},
                    "commits": sorted({_commit_of(r) for r in mine}),
                }
    if "partitions" in parts:
        jobs = [(rule.overrides["split_rule"], raw["seed"], episodes_for(MAZE, args)) for rule in SPLIT_RULES]
        for result in parallel_map(_partition_job, jobs, args.workers):
            raw["partitions"][result["split_rule"]] = result
    raw["wall_seconds"] = time.perf_counter() - started
    return raw


def episodes_for(env_id: str, args: argparse.Namespace) -> int:
    if args.quick:
        return QUICK_EPISODES[env_id]
    return max(1, round(PAPER_PROTOCOL[env_id].episodes * args.episodes_scale))


def command_line() -> str:
    return " ".join(["python", "scripts/reproduce_paper.py", *sys.argv[1:]])


def machine() -> dict[str, Any]:
    """What the run ran on (for the results page)."""
    import numba

    return {**machine_info(), "numpy": np.__version__, "numba": numba.__version__, "sb3_ertsq": __version__}


# --------------------------------------------------------------------------------------------------- summaries


def lengths_of(raw: dict[str, Any], env_id: str, method: Method) -> np.ndarray | None:
    run = raw["runs"].get(run_key(env_id, method))
    return None if run is None else np.asarray(run["lengths"], dtype=np.float64)


def threshold_cell(lengths: np.ndarray, threshold: float) -> tuple[str, float, float, float]:
    """'point [low, high]' of the episodes-to-threshold (censored values as '> E'), and the three numbers."""
    point, low, high = bootstrap_episodes_to_threshold(lengths, threshold, n_resamples=N_BOOTSTRAP)
    n = lengths.shape[1]

    def show(value: float) -> str:
        return f"> {n}" if value > n else f"{value:.0f}"

    return f"**{show(point)}** [{show(low)}, {show(high)}]", point, low, high


def paper_text(method: Method, env_id: str) -> str:
    """The paper's episodes for a method, or '–' for a method the paper does not have."""
    paper = method.paper_episodes.get(env_id)
    return "–" if paper is None else f"{paper:g}"


def inside(paper: float, low: float, high: float, n_episodes: int) -> str:
    if paper > n_episodes:
        return "–"
    return "yes" if low <= paper <= high else "no"


def methods_table(raw: dict[str, Any]) -> str:
    envs = [e for e in ENVS if e in raw["envs"]]
    head = ["method"]
    for env_id in envs:
        name = ENV_NAMES[env_id]
        head += [f"{name}: ours [95% CI]", f"{name}: paper", "paper in CI"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for method in METHODS:
        cells = [f"{method.paper_name} (`{method.label}`)"]
        for env_id in envs:
            lengths = lengths_of(raw, env_id, method)
            if lengths is None:
                cells += ["not run", paper_text(method, env_id), "–"]
                continue
            text, _, low, high = threshold_cell(lengths, PAPER_PROTOCOL[env_id].threshold)
            paper = method.paper_episodes.get(env_id)
            found = "–" if paper is None else inside(paper, low, high, lengths.shape[1])
            cells += [text, paper_text(method, env_id), found]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def split_rule_table(raw: dict[str, Any], env_id: str) -> str:
    threshold = SPLIT_THRESHOLD[env_id]
    lines = [
        f"| split rule | leaves: ours (mean ± 95% CI) | leaves: paper | episodes to ≤ {threshold} steps: "
        "ours [95% CI] | episodes: paper | paper in CI |",
        "|---|---|---|---|---|---|",
    ]
    for rule in SPLIT_RULES:
        lengths = lengths_of(raw, env_id, rule)
        assert rule.paper_leaves is not None
        paper_leaves, paper_episodes = rule.paper_leaves[env_id], rule.paper_episodes[env_id]
        if lengths is None:
            lines.append(f"| {rule.label} | not run | {paper_leaves:g} | not run | {paper_episodes:g} | – |")
            continue
        leaves = np.asarray(raw["runs"][run_key(env_id, rule)]["extra"]["n_leaves"], dtype=np.float64)
        mean, half = mean_curve_with_ci(leaves[:, None])
        text, _, low, high = threshold_cell(lengths, threshold)
        lines.append(
            f"| {rule.label}: {rule.paper_name} | **{mean[0]:.1f}** ± {half[0]:.1f} | {paper_leaves:g} | "
            f"{text} | {paper_episodes:g} | {inside(paper_episodes, low, high, lengths.shape[1])} |"
        )
    return "\n".join(lines)


def compute_table(raw: dict[str, Any]) -> str:
    lines = [
        "| run | rounds × episodes | env steps (all rounds) | compute (s, summed over rounds) | steps/s |",
        "|---|---|---|---|---|",
    ]
    for key, run in raw["runs"].items():
        lengths = np.asarray(run["lengths"])
        steps = int(lengths.sum())
        seconds = run["compute_seconds"]
        rate = f"{steps / seconds:,.0f}" if seconds > 0 else "–"
        lines.append(f"| `{key}` | {lengths.shape[0]} × {lengths.shape[1]} | {steps:,} | {seconds:.1f} | {rate} |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------------ figures


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_methods(raw: dict[str, Any], env_id: str, path: Path) -> None:
    """Fig. 9 / 12: the mean curves with 95% bands, on a log scale (left) and zoomed on the first episodes (right)."""
    plt = _pyplot()
    threshold = PAPER_PROTOCOL[env_id].threshold
    fig, (full, zoom) = plt.subplots(1, 2, figsize=(13, 4.8), dpi=110, gridspec_kw={"width_ratios": [1.25, 1]})
    curves = {
        method.label: mean_curve_with_ci(lengths)
        for method in METHODS
        if (lengths := lengths_of(raw, env_id, method)) is not None
    }
    # The log panel's floor: half the lowest mean; a band whose normal-approximation lower end is below it (or
    # negative) is drawn down to the floor.
    floor = 0.5 * min((float(mean.min()) for mean, _ in curves.values()), default=1.0)
    for method in METHODS:
        lengths = lengths_of(raw, env_id, method)
        if lengths is None:
            continue
        mean, half = curves[method.label]
        _, point, _, _ = threshold_cell(lengths, threshold)
        ours = f"> {lengths.shape[1]}" if point > lengths.shape[1] else f"{point:.0f}"
        label = f"{method.paper_name}: {ours} (paper {paper_text(method, env_id)})"
        episodes = np.arange(1, mean.size + 1)
        for ax in (full, zoom):
            line = ax.plot(episodes, mean, lw=1.3, label=label)[0]
            ax.fill_between(episodes, np.maximum(mean - half, floor), mean + half, color=line.get_color(), alpha=0.18, lw=0)
    for ax in (full, zoom):
        ax.axhline(threshold, color="k", ls=":", lw=1)
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
    rounds = raw["rounds"]
    full.set_yscale("log")
    full.set_ylim(bottom=floor)
    full.set_ylabel(f"steps per episode (mean of {rounds} rounds, 95% CI)")
    full.set_title("all episodes (log scale)")
    n_zoom = min(ZOOM_EPISODES[env_id], raw["episodes"][env_id])
    zoom.set_xlim(1, max(n_zoom, 2))
    zoom.set_ylim(0, PAPER_PROTOCOL[env_id].max_episode_steps * 1.05)
    zoom.set_title(f"first {n_zoom} episodes; dotted: the threshold {threshold}")
    zoom.legend(title="episodes to threshold: ours (paper)", fontsize=8, title_fontsize=8, loc="upper right")
    figure = FIGURE_FILES[env_id][1]
    fig.suptitle(f"{figure} reproduced: {ENV_NAMES[env_id]} ({env_id}), {rounds} rounds × {raw['episodes'][env_id]} episodes")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def plot_partitions(raw: dict[str, Any], path: Path) -> None:
    """Fig. 11: each split rule's leaf boxes after one maze round, over the maze layout."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle, Patch, Rectangle

    from sb3_ertsq.envs.maze import MAZE_CIRCLES, MAZE_GOAL, MAZE_RECTANGLES, MAZE_SIZE

    plt = _pyplot()
    rules = [rule for rule in SPLIT_RULES if rule.overrides["split_rule"] in raw["partitions"]]
    fig, axes = plt.subplots(1, len(rules), figsize=(5.2 * len(rules), 5.6), dpi=110, squeeze=False)
    for letter, rule, ax in zip("abc", rules, axes[0], strict=False):
        part = raw["partitions"][rule.overrides["split_rule"]]
        obstacles: list[Patch] = [Rectangle((x0, y0), x1 - x0, y1 - y0) for x0, y0, x1, y1 in MAZE_RECTANGLES]
        obstacles += [Circle((cx, cy), r) for cx, cy, r in MAZE_CIRCLES]
        ax.add_collection(PatchCollection(obstacles, facecolor="#5a5a78", edgecolor="none", zorder=1))
        gx0, gy0, gx1, gy1 = MAZE_GOAL
        ax.add_patch(Rectangle((gx0, gy0), gx1 - gx0, gy1 - gy0, facecolor="#3cb44b", edgecolor="none", zorder=1))
        boxes = [Rectangle((x0, y0), x1 - x0, y1 - y0) for x0, y0, x1, y1 in part["boxes"]]
        ax.add_collection(PatchCollection(boxes, facecolor="none", edgecolor="#c0392b", lw=0.45, zorder=2))
        ax.set_xlim(0, MAZE_SIZE)
        ax.set_ylim(0, MAZE_SIZE)
        ax.set_aspect("equal")
        ax.set_xticks(range(0, 301, 50))
        ax.set_yticks(range(0, 301, 50))
        ax.set_title(f"({letter}) {rule.label}: {part['n_leaves']} leaves", fontsize=11)
    part0 = raw["partitions"][rules[0].overrides["split_rule"]] if rules else {"seed": "-", "episodes": "-"}
    fig.suptitle(
        f"Fig. 11 reproduced: ERTS-Q's tree partitions of the maze after one round (seed {part0['seed']}, "
        f"{part0['episodes']} episodes); grey: obstacles, green: goal"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


# ----------------------------------------------------------------------------------------------------- markdown


def existing_discussion(path: Path) -> str | None:
    if not path.exists():
        return None
    text = path.read_text()
    begin, end = text.find(DISCUSSION_BEGIN), text.find(DISCUSSION_END)
    if begin < 0 or end < begin:
        return None
    return text[begin + len(DISCUSSION_BEGIN) : end].strip("\n")


def render_markdown(raw: dict[str, Any], discussion: str | None) -> str:
    m = raw["machine"]
    episodes = ", ".join(f"{ENV_NAMES[e]} {raw['episodes'][e]}" for e in ENVS if e in raw["episodes"])
    out = [
        "# Reproducing the paper's experiments (section 4)",
        "",
        "Written by `scripts/reproduce_paper.py` from the raw per-episode lengths in `results.json` (re-render "
        "with `--from-json`); the tables are not edited by hand. Only the discussion at the end is, and the "
        "script keeps it when it rewrites this page.",
        "",
    ]
    if raw["quick"]:
        out += [
            "**Quick smoke run** (`--quick`): a handful of episodes, not the paper's protocol; the numbers mean nothing.",
            "",
        ]
    out += [
        "## How it was run",
        "",
        "```bash",
        raw["command"],
        "```",
        "",
        "|  |  |",
        "|---|---|",
        f"| rounds | {raw['rounds']} (the paper: 40); round k of every method uses seed {raw['seed']} + k |",
        f"| episodes per round | {episodes} (the paper: mountain car 200, maze 500) |",
        f"| parts | {', '.join(raw['parts'])} |",
        f"| records | one per round, by the experiment engine: `{_shown_path(raw.get('records', ''))}`; every "
        "comparison paired on the same seeds: [the engine's report](reports/paper.md) |",
        f"| rounds' code | commit {', '.join(_record_commits(raw)) or '–'} (the records'; `git status` clean when "
        "they ran unless marked) |",
        f"| compute | {_compute_seconds(raw):,.0f} s of learning summed over the rounds (their records); this "
        f"invocation {raw['wall_seconds']:.0f} s with {raw['workers']} worker process{'es' * (raw['workers'] > 1)} |",
        f"| machine | {m['cpu']}, {m['logical_cores']} logical cores ({m['usable_cores']} usable), {m['os']} |",
        f"| software | Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, sb3_ertsq {m['sb3_ertsq']} "
        f"(this page rendered at commit {m['commit']}) |",
        f"| date | {m['date']} |",
        "",
        "Settings: `sb3_ertsq/hyperparams/<algo>.yml` (Tables I and III; the grid of discrete(·) is 40 × 40 for the "
        'mountain car and 60 × 60 for the maze, see `docs/paper-notes.md`). "Episodes to threshold" is the first '
        "episode at which the round-averaged episode length is at or below the threshold; the interval is a 95% "
        f'percentile bootstrap over rounds ({N_BOOTSTRAP} resamples); "> E" means not reached in the E episodes '
        'run. "Paper in CI" says whether the paper\'s number lies inside our interval.',
        "",
    ]
    if raw["runs"] and "methods" in raw["parts"]:
        out += methods_section(raw)
    if raw["runs"] and "split-rules" in raw["parts"]:
        out += split_rules_section(raw)
    if raw["partitions"]:
        out += partitions_section(raw)
    if raw["runs"]:
        out += ["## Compute per run", "", compute_table(raw), ""]
    out += [
        "## Discussion",
        "",
        DISCUSSION_BEGIN,
        discussion if discussion is not None else "(Not written yet: compare the tables above with the paper.)",
        DISCUSSION_END,
        "",
    ]
    return "\n".join(out)


def _commit_of(record: dict[str, Any]) -> str:
    provenance = record["provenance"]
    dirty = provenance.get("clean") is False
    return str(provenance.get("commit"))[:7] + (" + uncommitted changes" if dirty else "")


def _record_commits(raw: dict[str, Any]) -> list[str]:
    return sorted({commit for run in raw["runs"].values() for commit in run.get("commits", [])})


def _compute_seconds(raw: dict[str, Any]) -> float:
    return float(sum(run["compute_seconds"] for run in raw["runs"].values()))


def _shown_path(path: str) -> str:
    try:
        return str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return path


def methods_section(raw: dict[str, Any]) -> list[str]:
    out = [
        "## Episodes to threshold: the six methods (Figs. 9 and 12)",
        "",
        "Thresholds: 600 steps (mountain car, ≤ 2000 steps an episode), 1000 steps (maze, ≤ 5000 steps an episode).",
        "",
        methods_table(raw),
        "",
    ]
    for env_id in ENVS:
        if env_id in raw["envs"]:
            name, figure = FIGURE_FILES[env_id]
            out += [f"![{figure}: {ENV_NAMES[env_id]}](img/{name})", ""]
    return out


def split_rules_section(raw: dict[str, Any]) -> list[str]:
    out = [
        "## Split rules (Tables II and IV)",
        "",
        "ERTS-Q with each split-value rule, other settings unchanged. Leaves: the tree's leaf count at the end of "
        "each round, mean over rounds ± 1.96 standard errors. The AOM row is the same run as ERTS-Q above.",
        "",
    ]
    for env_id, table in (("MountainCarEnv-v0", "Table II"), (MAZE, "Table IV")):
        if env_id in raw["envs"]:
            out += [f"### {table}: {ENV_NAMES[env_id]}", "", split_rule_table(raw, env_id), ""]
    return out


def partitions_section(raw: dict[str, Any]) -> list[str]:
    leaves = ", ".join(
        f"{rule.label} {raw['partitions'][rule.overrides['split_rule']]['n_leaves']}"
        for rule in SPLIT_RULES
        if rule.overrides["split_rule"] in raw["partitions"]
    )
    return [
        "## Maze partitions after one round (Fig. 11)",
        "",
        f"Leaf boxes of ERTS-Q's tree after the first round (seed {raw['seed']}) with each split rule: {leaves} "
        "leaves (the same runs as round 0 of Table IV).",
        "",
        f"![Fig. 11: maze partitions](img/{PARTITION_FILE})",
        "",
    ]


def render(raw: dict[str, Any], output_dir: Path) -> Path:
    """Tables and figures of ``raw`` into ``output_dir`` (results.md, img/*.png); the markdown's path."""
    img = output_dir / "img"
    if raw["runs"] and "methods" in raw["parts"]:
        for env_id in ENVS:
            if env_id in raw["envs"]:
                plot_methods(raw, env_id, img / FIGURE_FILES[env_id][0])
    if raw["partitions"]:
        plot_partitions(raw, img / PARTITION_FILE)
    markdown = output_dir / "results.md"
    markdown.write_text(render_markdown(raw, existing_discussion(markdown)))
    return markdown


# --------------------------------------------------------------------------------------------------------- main


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=40, help="independent rounds (seeds) per method (the paper: 40)")
    parser.add_argument(
        "--episodes-scale",
        type=float,
        default=1.0,
        help="fraction of the paper's episodes per round (200 mountain car, 500 maze)",
    )
    parser.add_argument("--workers", type=int, default=2, help="processes running rounds in parallel")
    parser.add_argument("--only", nargs="+", choices=PARTS, default=list(PARTS), help="the parts to run")
    parser.add_argument("--envs", nargs="+", choices=ENVS, default=list(ENVS), help="the envs to run")
    parser.add_argument(
        "--records",
        type=Path,
        default=None,
        help="the experiment folder of the rounds' records (default experiments/results/paper, resumed; with --quick "
        "a temporary folder)",
    )
    parser.add_argument(
        "--output-dir",
        type=Path,
        default=None,
        help="where results.md, results.json and img/ go (default docs/; with --quick a temporary folder)",
    )
    parser.add_argument("--from-json", type=Path, default=None, help="re-render from a results.json instead of running")
    parser.add_argument("--quick", action="store_true", help="smoke run: 2 rounds of a few episodes")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.episodes_scale <= 0 or args.workers < 1:
        parser.error("--rounds and --workers must be >= 1 and --episodes-scale > 0")
    if args.quick:
        args.rounds = 2
    return args


def output_dir_of(args: argparse.Namespace) -> Path:
    """--output-dir if given; else docs/, or a fresh temporary folder for --quick (it never overwrites docs/)."""
    if args.output_dir is not None:
        return Path(args.output_dir)
    if args.quick:
        return Path(tempfile.mkdtemp(prefix="reproduce_paper_"))
    return ROOT / "docs"


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    output_dir = output_dir_of(args)
    output_dir.mkdir(parents=True, exist_ok=True)
    parts = [part for part in PARTS if part in args.only]
    if args.from_json is not None:
        raw = json.loads(args.from_json.read_text())
        if raw.get("format") != FORMAT_VERSION:
            raise SystemExit(f"{args.from_json}: not a results file of format {FORMAT_VERSION}")
        raw["parts"] = [part for part in raw["parts"] if part in parts]
        if "partitions" not in raw["parts"]:
            raw["partitions"] = {}
    else:
        records = args.records or (Path(tempfile.mkdtemp(prefix="paper_records_")) if args.quick else PAPER_RECORDS)
        raw = run_all(args, parts, [e for e in ENVS if e in args.envs], records)
        (output_dir / "results.json").write_text(json.dumps(raw, separators=(",", ":")) + "\n")
        if raw["runs"]:
            report_experiment(records, output_dir / "reports" / "paper.md")
    markdown = render(raw, output_dir)
    print(f"wall time {raw['wall_seconds']:.1f} s; wrote {markdown} and {output_dir / 'img'}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
