"""``sb3-ertsq experiment run``: the spec's runs that have no record yet, on a backend, each record written as it
arrives."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_ertsq.experiment.engine.backends import run_dask, run_local
from sb3_ertsq.experiment.engine.records import (
    SPEC_FILE,
    append_log,
    finished_runs,
    read_records,
    write_atomically,
    write_record,
)
from sb3_ertsq.experiment.engine.spec import ExperimentSpec, Run, parse_spec
from sb3_ertsq.experiment.provenance import code_state
from sb3_ertsq.experiment.registry import ExperimentError


@dataclass(frozen=True)
class RunSummary:
    """What one ``run`` did: the runs it ran, those it found finished, and its wall time."""

    ran: int
    skipped: int
    wall_seconds: float


def claim_folder(spec: ExperimentSpec, out: Path) -> None:
    """Write the spec into ``out`` (a new or empty folder), or check that ``out`` holds the same experiment."""
    out.mkdir(parents=True, exist_ok=True)
    spec_file = out / SPEC_FILE
    if spec_file.exists():
        held = parse_spec(spec_file.read_text(), str(spec_file))
        if held.name != spec.name:
            raise ExperimentError(f"{out} holds the experiment {held.name!r}, not {spec.name!r}; use another --out")
    write_atomically(spec_file, spec.text)


def run_experiment(
    spec: ExperimentSpec,
    out: Path,
    workers: int = 1,
    scheduler: str | None = None,
    log: Callable[[str], None] = print,
) -> RunSummary:
    """Run every run of ``spec`` that has no record in ``out`` (locally with ``workers`` processes, or on the Dask
    cluster at ``scheduler``) and write each record as it ends."""
    out = Path(out)
    claim_folder(spec, out)
    runs = spec.runs()
    done = finished_runs(spec, read_records(out), out)
    todo = [run for run in runs if run.run_id not in done]
    state = code_state()
    commit = str(state["commit"] or "unknown")
    where = f"the Dask scheduler at {scheduler}" if scheduler else f"{workers} local worker process{'es' * (workers > 1)}"
    started = time.perf_counter()

    def say(line: str) -> None:
        stamped = f"[{time.strftime('%Y-%m-%d %H:%M:%S')}] {line}"
        append_log(out, stamped)
        log(stamped)

    say(
        f"experiment {spec.name!r}: {len(runs)} runs, {len(done)} recorded already, {len(todo)} to run on {where} "
        f"(commit {commit[:12]}{'' if state['clean'] in (True, None) else ' + uncommitted changes'})"
    )
    count = 0

    def on_record(run: Run, record: dict[str, Any]) -> None:
        nonlocal count
        write_record(out, record)
        count += 1
        seconds = record["timings"]["learn_seconds"]
        say(f"{count}/{len(todo)} {run.run_id}: {len(record['lengths'])} episodes in {seconds:.1f} s")

    try:
        if scheduler is not None:
            run_dask(todo, scheduler, on_record)
        else:
            run_local(todo, workers, on_record)
    except KeyboardInterrupt:
        say(f"interrupted: {count} of {len(todo)} runs recorded; run again to resume")
        raise
    wall = time.perf_counter() - started
    say(f"done: {count} runs in {wall:.1f} s")
    return RunSummary(count, len(done), wall)
