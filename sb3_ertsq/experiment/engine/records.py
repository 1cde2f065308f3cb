"""An experiment folder: the spec it ran, one record file per finished run, and the run log.

    DIR/spec.yml                              the spec's text, as run
    DIR/records/<env>/<method>/<seed>.json    one finished run (written whole, then renamed: never half-written)
    DIR/records.jsonl.gz                      the same records packed into one file (``sb3-ertsq experiment pack``)
    DIR/log.txt                               what each ``run`` printed, appended

A record is written by the process that dispatches the runs, as soon as its run ends, so that a crash, a Ctrl-C
or a dead worker loses only the runs in flight; ``run`` never runs a run whose record is there again. A record file
that does not parse, or whose run is not the one the spec now defines, is refused with an error naming it.
"""

from __future__ import annotations

import gzip
import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from sb3_ertsq.experiment.engine.execute import RECORD_FORMAT
from sb3_ertsq.experiment.engine.spec import ExperimentSpec, Run, hash_definition
from sb3_ertsq.experiment.registry import ExperimentError

SPEC_FILE = "spec.yml"
RECORDS_DIR = "records"
PACK_FILE = "records.jsonl.gz"
LOG_FILE = "log.txt"
# mkstemp makes files only their owner may read; a record is as readable as any file the user writes
FILE_MODE = 0o644
RECORD_KEYS = ("format", "run", "method", "definition", "definition_hash", "lengths", "returns", "timings")


def record_path(out: Path, run_id: str) -> Path:
    env_id, method, seed = run_id.split("/")
    return out / RECORDS_DIR / env_id / method / f"{seed}.json"


def write_atomically(path: Path, text: str | bytes) -> None:
    """``text`` into ``path`` through a temporary file in the same folder, synced and renamed over it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(text.encode() if isinstance(text, str) else text)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp_name, FILE_MODE)
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise


def write_record(out: Path, record: dict[str, Any]) -> Path:
    path = record_path(out, record["run"])
    write_atomically(path, json.dumps(record, separators=(",", ":")) + "\n")
    return path


def _checked(record: Any, where: str) -> dict[str, Any]:
    if not isinstance(record, dict) or any(key not in record for key in RECORD_KEYS):
        raise ExperimentError(f"{where} is not a run record (it needs the keys {', '.join(RECORD_KEYS)})")
    if record["format"] != RECORD_FORMAT:
        raise ExperimentError(f"{where}: a record of format {record['format']!r}; this version reads {RECORD_FORMAT}")
    if not isinstance(record["definition"], dict) or hash_definition(record["definition"]) != record["definition_hash"]:
        raise ExperimentError(f"{where} is damaged: its run's definition does not match the hash it was written with")
    return record


def _from_files(out: Path) -> Iterable[tuple[str, dict[str, Any]]]:
    for path in sorted((out / RECORDS_DIR).glob("*/*/*.json")):
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError) as error:
            raise ExperimentError(f"{path} is damaged ({error}); delete it to run that run again") from None
        yield str(path), _checked(record, str(path))


def _from_pack(out: Path) -> Iterable[tuple[str, dict[str, Any]]]:
    path = out / PACK_FILE
    if not path.exists():
        return
    try:
        with gzip.open(path, "rt") as handle:
            lines = handle.read().splitlines()
    except (OSError, EOFError) as error:
        raise ExperimentError(f"{path} is damaged ({error})") from None
    for number, line in enumerate(lines, 1):
        where = f"{path}, line {number}"
        try:
            record = json.loads(line)
        except ValueError as error:
            raise ExperimentError(f"{where} is damaged ({error})") from None
        yield where, _checked(record, where)


def read_records(out: Path) -> dict[str, dict[str, Any]]:
    """Every record of the folder by run id (the packed ones, then the files; a run in both must agree)."""
    found: dict[str, dict[str, Any]] = {}
    for where, record in [*_from_pack(out), *_from_files(out)]:
        previous = found.get(record["run"])
        if previous is not None and previous["definition_hash"] != record["definition_hash"]:
            raise ExperimentError(f"{where}: run {record['run']} is recorded twice, with different definitions")
        found[record["run"]] = record
    return found


def finished_runs(spec: ExperimentSpec, records: dict[str, dict[str, Any]], out: Path) -> set[str]:
    """The spec's runs that have a record; a record of one of its runs under another definition is an error."""
    done = set()
    for run in spec.runs():
        record = records.get(run.run_id)
        if record is None:
            continue
        if record["definition_hash"] != run.definition_hash():
            raise ExperimentError(
                f"{record_path(out, run.run_id)} holds run {run.run_id} with other settings than the spec's "
                f"({_difference(record['definition'], run)}); use another --out, or delete the record to run it again"
            )
        done.add(run.run_id)
    return done


def _difference(recorded: dict[str, Any], run: Run) -> str:
    now = json.loads(json.dumps(run.definition(), default=repr))
    keys = sorted(set(recorded) | set(now))
    changed = [key for key in keys if recorded.get(key) != now.get(key)]
    parts = []
    for key in changed:
        if key == "arguments":
            a, b = recorded.get(key) or {}, now.get(key) or {}
            names = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            parts.append(f"{key} " + ", ".join(f"{k}: {a.get(k)!r} -> {b.get(k)!r}" for k in names))
        else:
            parts.append(key)
    return "; ".join(parts) or "unknown"


def pack(out: Path) -> tuple[Path, int]:
    """Pack every record of the folder into ``records.jsonl.gz`` (sorted by run id; gzip's time stamp left out, so
    the same records give the same bytes) and remove the record files; (the pack's path, its records)."""
    records = read_records(out)
    path = out / PACK_FILE
    lines = "".join(json.dumps(records[key], separators=(",", ":"), sort_keys=True) + "\n" for key in sorted(records))
    write_atomically(path, gzip.compress(lines.encode(), mtime=0))
    for record_file in (out / RECORDS_DIR).glob("*/*/*.json"):
        record_file.unlink()
    for folder in sorted((out / RECORDS_DIR).glob("**/"), reverse=True):
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
    return path, len(records)


def append_log(out: Path, line: str) -> None:
    with open(out / LOG_FILE, "a") as handle:
        handle.write(line + "\n")
