"""``sb3-ertsq experiment report``: an experiment folder's records as tables and plots, every comparison paired.

For each env: a summary per method (the paper's first crossing with its bootstrap interval, the per-run metrics'
means with theirs, speed, the tree's size), then one table per metric of each method against the reference
*on the same seeds*: the mean paired difference with its bootstrap interval, how many seeds it is better on, the
two-sided Wilcoxon signed-rank p-value (the paired permutation test's for the pooled first crossing) and Holm's
adjustment over the rows of the table. A difference is called better or worse only when its Holm-adjusted p is
below 0.05 *and* its interval excludes 0. Across envs: the IQM of per-env normalized scores with stratified
bootstrap intervals, the probability of improvement over the reference, and performance profiles (rliable's
aggregates, :mod:`sb3_ertsq.experiment.stats`).

Records of seeds the spec lists under ``tuning_seeds`` are refused (a number on the seeds a choice was made on
overstates it), unless ``allow_tuning_seeds``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from sb3_ertsq.experiment.engine.metrics import Metric, first_crossing, first_crossing_batch, metrics_for
from sb3_ertsq.experiment.engine.records import SPEC_FILE, finished_runs, read_records
from sb3_ertsq.experiment.engine.results import Comparison, EnvRecords
from sb3_ertsq.experiment.engine.spec import EnvPlan, ExperimentSpec, parse_spec
from sb3_ertsq.experiment.protocol import bootstrap_episodes_to_threshold, paired_interval
from sb3_ertsq.experiment.registry import ExperimentError
from sb3_ertsq.experiment.stats import (
    PairedDifference,
    holm,
    iqm_across_envs,
    paired_difference,
    paired_statistic_difference,
    probability_of_improvement,
)

LEVEL = 0.05
REPORT_FILE = "report.md"
NUMBERS_FILE = "report.json"
FIRST_CROSSING = "first_crossing"


def collect(spec: ExperimentSpec, folder: Path, allow_tuning_seeds: bool = False) -> dict[str, EnvRecords]:
    """The folder's records of ``spec``'s runs, env by env, checked against the spec and its tuning seeds."""
    records = read_records(folder)
    finished_runs(spec, records, folder)  # a record of another definition is refused
    tuned = sorted({r["definition"]["seed"] for r in records.values()} & set(spec.tuning_seeds))
    if tuned and not allow_tuning_seeds:
        raise ExperimentError(
            f"{folder} has records on seeds {tuned}, which the spec lists as tuning seeds (a choice was made on them, "
            "so their numbers overstate it); report held-out seeds, or pass --allow-tuning-seeds to report them anyway"
        )
    out = {}
    for env_id, env in spec.envs.items():
        have = {method: {seed for seed in spec.seeds if f"{env_id}/{method}/{seed}" in records} for method in spec.methods}
        have = {method: seeds for method, seeds in have.items() if seeds}
        if not have:
            continue
        common = [seed for seed in spec.seeds if all(seed in seeds for seeds in have.values())]
        missing = {method: [s for s in spec.seeds if s not in seeds] for method, seeds in have.items()}
        by_method = {method: [records[f"{env_id}/{method}/{seed}"] for seed in common] for method in have}
        out[env_id] = EnvRecords(env, common, by_method, {m: s for m, s in missing.items() if s})
    if not out:
        raise ExperimentError(f"{folder} has no records of the spec's runs yet (sb3-ertsq experiment run first)")
    return out


# ---------------------------------------------------------------------------------------------------- numbers
def _mean_interval(values: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    if values.size < 2:
        return float(values.mean()), float("nan"), float("nan")
    low, high = paired_interval(values, np.random.default_rng(seed))
    return float(values.mean()), low, high


def summarize(spec: ExperimentSpec, env_records: EnvRecords) -> dict[str, dict[str, Any]]:
    """Per method: the pooled first crossing and each metric's mean, with 95% bootstrap intervals over seeds."""
    env = env_records.env
    out = {}
    for method, records in env_records.by_method.items():
        row: dict[str, Any] = {"runs": len(records)}
        if env.threshold is not None and len(records) >= 1:
            point, low, high = bootstrap_episodes_to_threshold(env_records.lengths(method), env.threshold)
            row[FIRST_CROSSING] = (point, low, high)
        for metric in metrics_for(env, spec.final_episodes):
            row[metric.key] = _mean_interval(np.asarray([metric.value(r, env, spec.final_episodes) for r in records]))
        speeds = [r["timings"]["steps_per_second"] for r in records if r["timings"].get("steps_per_second")]
        row["steps_per_second"] = float(np.median(speeds)) if speeds else None
        row["learn_seconds"] = float(np.median([r["timings"]["learn_seconds"] for r in records]))
        leaves = [r["extra"]["n_leaves"] for r in records if "n_leaves" in r.get("extra", {})]
        row["leaves"] = float(np.mean(leaves)) if leaves else None
        out[method] = row
    return out


def _verdict(difference: PairedDifference, holm_p: float, higher_is_better: bool) -> str:
    if holm_p >= LEVEL or difference.low <= 0 <= difference.high:
        return "no difference found"
    return "better" if (difference.mean > 0) == higher_is_better else "worse"


def compare(spec: ExperimentSpec, env_records: EnvRecords, reference: str) -> dict[str, tuple[str, bool, list[Comparison]]]:
    """Per metric (the first crossing included where there is a threshold): (title, higher is better, the paired
    comparisons of every other method with ``reference``, Holm-adjusted over the table)."""
    env = env_records.env
    others = [m for m in env_records.by_method if m != reference]
    if reference not in env_records.by_method or not others or len(env_records.seeds) < 2:
        return {}
    tables: dict[str, tuple[str, bool, list[PairedDifference]]] = {}
    wins: dict[str, list[int | None]] = {}
    if env.threshold is not None:
        threshold = env.threshold

        def statistic(batch: np.ndarray) -> np.ndarray:
            return first_crossing_batch(batch, threshold)

        base = env_records.lengths(reference)
        rows = [paired_statistic_difference(env_records.lengths(m), base, statistic) for m in others]
        tables[FIRST_CROSSING] = (f"episodes until the mean episode length is <= {threshold:g}", False, rows)
        wins[FIRST_CROSSING] = [None] * len(others)
    for metric in metrics_for(env, spec.final_episodes):
        base_values = _values(metric, env_records, reference, spec.final_episodes)
        values = [_values(metric, env_records, m, spec.final_episodes) for m in others]
        rows = [paired_difference(v, base_values) for v in values]
        tables[metric.key] = (metric.title, metric.higher_is_better, rows)
        sign = 1.0 if metric.higher_is_better else -1.0
        wins[metric.key] = [int(np.sum(sign * (v - base_values) > 0)) for v in values]
    out = {}
    for key, (title, higher, rows) in tables.items():
        adjusted = holm([row.p_value for row in rows])
        comparisons = [
            Comparison(m, row, p, _verdict(row, p, higher), w)
            for m, row, p, w in zip(others, rows, adjusted, wins[key], strict=True)
        ]
        out[key] = (title, higher, comparisons)
    return out


def _values(metric: Metric, env_records: EnvRecords, method: str, k: int) -> np.ndarray:
    return np.asarray([metric.value(r, env_records.env, k) for r in env_records.by_method[method]], dtype=np.float64)


def primary_metric(env: EnvPlan, final_episodes: int) -> Metric:
    """The metric aggregated across envs: the greedy return where there is an evaluation, else the first per-run
    metric (the area under the episode-length curve of an episode budget)."""
    found = metrics_for(env, final_episodes)
    return next((m for m in found if m.key == "evaluation"), found[0])


def normalized_scores(spec: ExperimentSpec, envs: dict[str, EnvRecords]) -> dict[str, dict[str, np.ndarray]]:
    """Per method, per env: each run's primary metric mapped to [0, 1] by the env's range over every method's runs
    (1 = the best run of the env), so that envs of different scales can be aggregated."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for env_id, env_records in envs.items():
        metric = primary_metric(env_records.env, spec.final_episodes)
        raw = {m: _values(metric, env_records, m, spec.final_episodes) for m in env_records.by_method}
        everything = np.concatenate(list(raw.values()))
        low, high = float(everything.min()), float(everything.max())
        span = high - low if high > low else 1.0
        for method, values in raw.items():
            scaled = (values - low) / span
            out.setdefault(method, {})[env_id] = scaled if metric.higher_is_better else 1.0 - scaled
    return out


# --------------------------------------------------------------------------------------------------- markdown
def _show(value: float | None, digits: int = 1) -> str:
    if value is None or not np.isfinite(value):
        return "–"
    return f"{value:,.{digits}f}"


def _interval(values: tuple[float, float, float], digits: int = 1) -> str:
    mean, low, high = values
    return f"**{_show(mean, digits)}** [{_show(low, digits)}, {_show(high, digits)}]"


def _crossing(values: tuple[float, float, float], episodes: int) -> str:
    def one(v: float) -> str:
        return f"> {episodes}" if v > episodes else f"{v:.0f}"

    return f"**{one(values[0])}** [{one(values[1])}, {one(values[2])}]"


def _label(spec: ExperimentSpec, method: str) -> str:
    label = spec.methods[method].label
    return f"`{method}`" + (f" ({label})" if label else "")


def render(
    spec: ExperimentSpec,
    envs: dict[str, EnvRecords],
    summaries: dict[str, dict[str, dict[str, Any]]],
    comparisons: dict[str, dict[str, tuple[str, bool, list[Comparison]]]],
    aggregates: dict[str, Any],
    reference: str | None,
    images: dict[str, str],
) -> str:
    lines = [f"# Experiment `{spec.name}`", ""]
    if spec.description:
        lines += [spec.description.strip(), ""]
    commits = sorted(
        {
            f"{(r['provenance'].get('commit') or 'unknown')[:12]}"
            + ("" if r["provenance"].get("clean") in (True, None) else " + uncommitted changes")
            for er in envs.values()
            for records in er.by_method.values()
            for r in records
        }
    )
    versions = sorted(
        {
            r["provenance"]["versions"].get("sb3-ertsq", "?")
            for er in envs.values()
            for records in er.by_method.values()
            for r in records
        }
    )
    lines += [
        f"Written by `sb3-ertsq experiment report` from the records of the runs (commit{'s' * (len(commits) > 1)} "
        f"{', '.join(commits)}; sb3_ertsq {', '.join(versions)}). Intervals are 95% bootstrap intervals over seeds; "
        f"paired differences are method - `{reference}` on the same seeds; p: two-sided Wilcoxon signed-rank test "
        "(paired permutation test for the pooled first crossing), Holm-adjusted over each table's rows; a "
        f"difference is called better or worse when the adjusted p < {LEVEL} and its interval excludes 0.",
        "",
    ]
    if spec.tuning_seeds:
        lines += [f"Tuning seeds (refused): {_seed_text(spec.tuning_seeds)}.", ""]
    for env_id, env_records in envs.items():
        env = env_records.env
        budget = f"{env.episodes} episodes (<= {env.max_episode_steps} steps)" if env.episodes else f"{env.steps:,} steps"
        lines += [f"## {env_id}", "", f"{len(env_records.seeds)} seeds ({_seed_text(env_records.seeds)}), {budget}."]
        for method, seeds in env_records.missing.items():
            lines.append(f"- `{method}` has no record yet for seeds {_seed_text(seeds)} (left out of every table)")
        lines.append("")
        metrics = metrics_for(env, spec.final_episodes)
        head = ["method"]
        if env.threshold is not None:
            head.append(f"first crossing of {env.threshold:g}")
        head += [m.title for m in metrics] + ["steps/s (median)", "leaves"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for method, row in summaries[env_id].items():
            cells = [_label(spec, method)]
            if env.threshold is not None:
                assert env.episodes is not None
                cells.append(_crossing(row[FIRST_CROSSING], env.episodes))
            cells += [_interval(row[m.key]) for m in metrics]
            cells += [_show(row["steps_per_second"], 0), _show(row["leaves"], 0)]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
        if env_id in images:
            lines += [f"![{env_id}]({images[env_id]})", ""]
        for title, higher, rows in comparisons.get(env_id, {}).values():
            better = "higher" if higher else "lower"
            lines += [
                f"### {env_id}: {title}, paired against `{reference}` ({better} is better)",
                "",
                "| method | Δ mean [95% CI] | seeds better | p | Holm p | verdict |",
                "|---|---|---|---|---|---|",
            ]
            for c in rows:
                d = c.difference
                wins = "–" if c.wins is None else f"{c.wins}/{d.n}"
                lines.append(
                    f"| {_label(spec, c.method)} | {d.mean:+,.1f} [{d.low:+,.1f}, {d.high:+,.1f}] | {wins} | "
                    f"{d.p_value:.2g} | {c.holm_p:.2g} | {c.verdict} |"
                )
            lines.append("")
        if f"{env_id} paired" in images:
            lines += [f"![{env_id}: paired differences]({images[f'{env_id} paired']})", ""]
    if aggregates:
        lines += [
            "## Across envs",
            "",
            "Each run's score on its env's main metric (the greedy return where there is one, else the mean episode "
            "length), scaled to [0, 1] by the env's range over every run of every method (1: the env's best run). "
            "IQM: interquartile mean of all runs, 95% stratified-bootstrap interval; P(> reference): the "
            f"probability that a run of the method beats a run of `{reference}` on the same env.",
            "",
            "| method | IQM [95% CI] | P(> reference) |",
            "|---|---|---|",
        ]
        for method, numbers in aggregates.items():
            improvement = numbers.get("probability_of_improvement")
            lines.append(
                f"| {_label(spec, method)} | {_interval(numbers['iqm'], 3)} | "
                f"{'–' if improvement is None else f'{improvement:.2f}'} |"
            )
        lines.append("")
        if "profile" in images:
            lines += [f"![performance profiles]({images['profile']})", ""]
    return "\n".join(lines)


def _seed_text(seeds: Any) -> str:
    seeds = list(seeds)
    if seeds and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    return ", ".join(map(str, seeds))


# ------------------------------------------------------------------------------------------------------ entry
def report_experiment(
    folder: str | Path,
    output: str | Path | None = None,
    reference: str | None = None,
    allow_tuning_seeds: bool = False,
    plots: bool = True,
) -> Path:
    """Write ``report.md``, ``report.json`` and ``img/*.png`` of the experiment in ``folder`` into ``output`` (a
    folder, default ``folder``), or, when ``output`` ends in ``.md``, that page with its ``.json`` and ``img/``
    beside it; the page's path."""
    folder = Path(folder)
    spec_file = folder / SPEC_FILE
    if not spec_file.exists():
        raise ExperimentError(f"{folder} is not an experiment folder (it has no {SPEC_FILE}): run experiment run first")
    spec = parse_spec(spec_file.read_text(), str(spec_file))
    reference = reference or spec.reference or next(iter(spec.methods))
    if reference not in spec.methods:
        raise ExperimentError(f"--reference {reference!r} is not a method of the spec ({', '.join(spec.methods)})")
    envs = collect(spec, folder, allow_tuning_seeds)
    summaries = {env_id: summarize(spec, er) for env_id, er in envs.items()}
    comparisons = {env_id: compare(spec, er, reference) for env_id, er in envs.items()}
    aggregates: dict[str, Any] = {}
    scores: dict[str, dict[str, np.ndarray]] = {}
    if len(envs) > 1:
        scores = normalized_scores(spec, envs)
        complete = {m: s for m, s in scores.items() if set(s) == set(envs)}
        for method, by_env in complete.items():
            aggregate = iqm_across_envs(by_env)
            numbers: dict[str, Any] = {"iqm": (aggregate.value, aggregate.low, aggregate.high)}
            if method != reference and reference in complete:
                numbers["probability_of_improvement"] = probability_of_improvement(by_env, complete[reference])
            aggregates[method] = numbers
    # a folder (report.md, report.json, img/ in it) or a page's path (PAGE.md, PAGE.json and img/ beside it)
    page = Path(output) if output is not None and Path(output).suffix == ".md" else None
    target = page.parent if page is not None else Path(output) if output is not None else folder
    page = page if page is not None else target / REPORT_FILE
    target.mkdir(parents=True, exist_ok=True)
    images: dict[str, str] = {}
    if plots:
        from sb3_ertsq.experiment.engine.figures import plot_curves, plot_paired, plot_profiles

        for env_id, er in envs.items():
            slug = env_id.replace("/", "_")
            if er.env.episodes is not None:
                images[env_id] = plot_curves(spec, er, reference, target / "img" / f"{spec.name}_{slug}_curves.png")
            if comparisons[env_id]:
                images[f"{env_id} paired"] = plot_paired(
                    spec, er, comparisons[env_id], reference, target / "img" / f"{spec.name}_{slug}_paired.png"
                )
        if scores:
            images["profile"] = plot_profiles(scores, target / "img" / f"{spec.name}_profiles.png")
        images = {key: str(Path(path).relative_to(target)) for key, path in images.items()}
    text = render(spec, envs, summaries, comparisons, aggregates, reference, images)
    page.write_text(text + "\n")
    numbers_out = {
        "experiment": spec.name,
        "reference": reference,
        "envs": {
            env_id: {
                "seeds": er.seeds,
                "summary": summaries[env_id],
                "paired": {
                    key: [
                        {
                            "method": c.method,
                            **c.difference.__dict__,
                            "holm_p": c.holm_p,
                            "verdict": c.verdict,
                            "wins": c.wins,
                        }
                        for c in rows
                    ]
                    for key, (_, _, rows) in comparisons[env_id].items()
                },
            }
            for env_id, er in envs.items()
        },
        "across_envs": aggregates,
    }
    numbers_file = target / NUMBERS_FILE if page.name == REPORT_FILE else page.with_suffix(".json")
    numbers_file.write_text(json.dumps(numbers_out, indent=1, default=float) + "\n")
    return page


__all__ = ["Comparison", "EnvRecords", "collect", "compare", "first_crossing", "report_experiment", "summarize"]
