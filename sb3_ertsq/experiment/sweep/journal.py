"""The journal file of a sweep (Optuna's ``JournalFileBackend``): checking it for torn records, and repairing it.

Optuna appends one JSON record per line. A write cut short (a full disk, a killed machine) leaves a torn line;
Optuna reads past a torn *last* line (it may be a write in progress), but once any worker appends after it, every
later reader fails on it with a ``JSONDecodeError``, and the study can no longer be opened. :func:`check_journal`
finds such a line and names it; :func:`repair_journal` (``sb3-ertsq sweep --repair-storage``) rewrites the file with
every complete record, the torn fragments left out, after copying the original aside. Repair with the study's
workers stopped: a running worker keeps byte offsets into the file it read.

:func:`journal_backend` is Optuna's file backend with :class:`JournalLock`, Optuna's lock without its one false
error (see there).
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sb3_ertsq.experiment.registry import ExperimentError

# Optuna writes every record as json.dumps(log, separators=(",", ":")), its first key the operation.
RECORD_START = b'{"op_code":'
OP_CODE = re.compile(rb'^\{"op_code":(\d+)')
# Optuna's journal operations (optuna.storages.journal JournalOperation), by op_code, for the repair's report.
OPERATIONS = (
    "create study", "delete study", "set study user attr", "set study system attr", "create trial",
    "set trial param", "set trial state and values", "set trial intermediate value", "set trial user attr",
    "set trial system attr", "discard trials",
)  # fmt: skip
# The operations whose loss renumbers what follows (Optuna numbers studies and trials by their creation records).
CREATING_OPS = {0: "create study", 4: "create trial"}


@dataclass
class TornLine:
    """A line of the journal that is not one complete record."""

    number: int  # 1-based
    fragment: bytes  # the torn bytes that are not a record
    kept: bytes | None  # a complete record found at its end (appended after the torn write), or None

    @property
    def op_code(self) -> int | None:
        match = OP_CODE.match(self.fragment)
        return int(match.group(1)) if match else None


@dataclass
class RepairReport:
    """What :func:`repair_journal` did."""

    path: Path
    backup: Path | None
    records: int  # complete records in the repaired file
    torn: list[TornLine] = field(default_factory=list)

    def summary(self) -> str:
        if not self.torn:
            return f"{self.path}: {self.records} records, none torn; nothing to repair"
        lines = [f"{self.path}: kept {self.records} complete records, left out {len(self.torn)} torn fragment(s):"]
        for torn in self.torn:
            op = torn.op_code
            if op is None:
                what = "unreadable bytes"
            else:
                what = f"a '{OPERATIONS[op]}' record" if op < len(OPERATIONS) else f"an op_code {op} record"
            kept = "; the record appended after it is kept" if torn.kept else ""
            lines.append(f"  line {torn.number}: {len(torn.fragment)} bytes of {what}{kept}")
            if op in CREATING_OPS:
                lines.append(f"    (the lost {CREATING_OPS[op]} may renumber the studies or trials recorded after it)")
        lines.append(f"the original is kept at {self.backup}")
        return "\n".join(lines)


def _is_record(line: bytes) -> bool:
    try:
        return isinstance(json.loads(line), dict)
    except (ValueError, UnicodeDecodeError):
        return False


def _split(line: bytes) -> tuple[bytes, bytes | None]:
    """A torn line as (the torn fragment, the complete record appended after it or None)."""
    body = line.rstrip(b"\r\n")
    start = body.find(RECORD_START, 1)
    while start != -1:
        if _is_record(body[start:]):
            return body[:start], body[start:] + b"\n"
        start = body.find(RECORD_START, start + 1)
    return body, None


def torn_lines(path: Path) -> tuple[list[bytes], list[TornLine]]:
    """The complete records of the journal at ``path`` (with their newlines) and its torn lines. A last line without
    its newline is a write in progress, not torn: it is neither (Optuna reads it once it is whole)."""
    records, torn = [], []
    with path.open("rb") as handle:
        lines = handle.readlines()
    for number, line in enumerate(lines, start=1):
        if number == len(lines) and not line.endswith(b"\n"):
            break
        if line.endswith(b"\n") and _is_record(line):
            records.append(line)
            continue
        fragment, kept = _split(line)
        torn.append(TornLine(number, fragment, kept))
        if kept is not None:
            records.append(kept)
    return records, torn


def check_journal(path: Path) -> None:
    """Refuse, naming the file and line, a journal that Optuna would fail on (a torn line with records after it)."""
    if not path.is_file():
        return
    _, torn = torn_lines(path)
    if torn:
        first, more = torn[0], f" and {len(torn) - 1} more" if len(torn) > 1 else ""
        raise ExperimentError(
            f"{path}: line {first.number} is a torn record ({len(first.fragment)} bytes that are not complete JSON, "
            f"left by a write that was cut short, e.g. on a full disk){more}; "
            f"Optuna cannot open the study. Repair it, keeping every complete record: "
            f"sb3-ertsq sweep --repair-storage --storage {path}"
        )


@functools.cache
def journal_lock_class() -> type:
    """:class:`JournalLock` (built on first use: Optuna is imported only when a sweep runs)."""
    from optuna.storages.journal import JournalFileSymlinkLock

    class JournalLock(JournalFileSymlinkLock):
        """Optuna's default journal lock, whose ``release()`` does not fail when the lock is already gone.

        Optuna's ``release()`` raises ``RuntimeError("did not possess lock")`` when the lock file is not there,
        which happens in two cases that are not errors: another worker released it by force (Optuna's 30 s
        grace period) while this one was stopped or suspended holding it, after its write was made; and a
        Ctrl-C that lands in ``acquire()`` before the lock was taken, where Optuna releases on the way out,
        so that the ``RuntimeError`` replaced the ``KeyboardInterrupt`` and a sweep took the Ctrl-C for one
        failed trial.
        """

        def release(self) -> None:
            with contextlib.suppress(RuntimeError):
                super().release()

    return JournalLock


def journal_backend(path: Path) -> Any:
    """Optuna's ``JournalFileBackend`` on ``path``, locked by :class:`JournalLock`."""
    from optuna.storages.journal import JournalFileBackend

    return JournalFileBackend(str(path), lock_obj=journal_lock_class()(str(path)))


def repair_journal(path: Path) -> RepairReport:
    """Rewrite the journal at ``path`` with its complete records only (torn fragments left out), under Optuna's own
    lock (no worker writes meanwhile), after copying the original to ``<path>.torn-<unix time>``; the result is
    opened with Optuna before it replaces the original, so a repair never leaves a journal Optuna cannot read."""
    if not path.is_file():
        raise ExperimentError(f"--repair-storage: no journal file at {path}")
    lock = journal_lock_class()(str(path))
    lock.acquire()
    try:
        records, torn = torn_lines(path)
        report = RepairReport(path, None, len(records), torn)
        if not torn:
            return report
        report.backup = path.with_name(f"{path.name}.torn-{int(time.time())}")
        shutil.copy2(path, report.backup)
        candidate = path.with_name(f"{path.name}.repaired")
        candidate.write_bytes(b"".join(records))
        try:
            _open_with_optuna(candidate)
        except Exception as error:
            candidate.unlink()
            raise ExperimentError(
                f"--repair-storage: {path} without its torn lines still does not open with Optuna ({error}); "
                f"it is left as it was"
            ) from error
        shutil.copymode(path, candidate)
        os.replace(candidate, path)  # atomic: a crash leaves the original or the repaired file, never half of one
        return report
    finally:
        lock.release()


def _open_with_optuna(path: Path) -> None:
    import optuna

    storage = optuna.storages.JournalStorage(journal_backend(path))
    for study in storage.get_all_studies():
        storage.get_all_trials(study._study_id, deepcopy=False)


__all__ = ["RepairReport", "TornLine", "check_journal", "journal_backend", "repair_journal", "torn_lines"]
