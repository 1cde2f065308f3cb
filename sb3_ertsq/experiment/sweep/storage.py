"""Where a sweep's trials live, and how a trial whose worker died is noticed: a journal file (no server) or an RDB
(PostgreSQL) with Optuna's heartbeat, and the journal's heartbeat of our own (Optuna's journal has none).
"""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from sb3_ertsq.experiment.registry import ExperimentError
from sb3_ertsq.experiment.sweep.journal import check_journal, journal_backend
from sb3_ertsq.experiment.sweep.settings import SweepSettings


def journal_path(storage: str | None, output_dir: Path) -> Path:
    """The journal file of ``--storage`` (a ``.log`` path, or None: ``<output-dir>/study.log``)."""
    return output_dir / "study.log" if storage is None else Path(storage)


def resolve_storage(storage: str | None, output_dir: Path, n_jobs: int, workers_hint: int = 1) -> Any:
    """The Optuna storage: a journal file by default or for a ``.log`` path, else the URL as given.

    SQLite is warned about when more than one worker may write: it locks the whole file per write, and concurrent
    workers fail with "database is locked" (use the journal file or PostgreSQL).
    """
    import optuna

    if storage is None or storage.endswith(".log"):
        path = journal_path(storage, output_dir)
        path.parent.mkdir(parents=True, exist_ok=True)
        check_journal(path)
        return optuna.storages.JournalStorage(journal_backend(path))
    if "://" not in storage:
        raise ExperimentError(f"--storage must be a path ending in .log or an Optuna URL (postgresql://...), got {storage!r}")
    if storage.startswith("sqlite") and max(n_jobs, workers_hint) > 1:
        warnings.warn(
            "SQLite storage with more than one worker: SQLite locks the whole file on every write, so concurrent workers "
            "fail with 'database is locked'; use a journal file (--storage study.log) or PostgreSQL",
            UserWarning,
            stacklevel=2,
        )
    return storage


# The PostgreSQL advisory lock that workers take while Optuna creates or upgrades its tables (any fixed 64-bit key:
# the server's locks are per database, and only this package's workers take this one).
SCHEMA_LOCK_KEY = 0x5B3E_27A5_0001
# Other RDBs have no advisory lock: a worker that loses the race to create the tables tries again this many times.
SCHEMA_ATTEMPTS = 5


@contextlib.contextmanager
def schema_lock(url: str) -> Iterator[None]:
    """Hold PostgreSQL's advisory lock :data:`SCHEMA_LOCK_KEY` meanwhile (nothing for other RDBs).

    Workers started together on a fresh database (a cluster job array) would otherwise each create Optuna's tables
    at once, and all but one fail with ``UniqueViolation`` on PostgreSQL's catalog: with the lock the first creates
    them and the others find them there.
    """
    if not url.startswith(("postgresql", "postgres:")):
        yield
        return
    import sqlalchemy
    from sqlalchemy.pool import NullPool

    engine = sqlalchemy.create_engine(url, poolclass=NullPool)
    try:
        with engine.connect() as connection:
            connection.execute(sqlalchemy.text("SELECT pg_advisory_lock(:key)"), {"key": SCHEMA_LOCK_KEY})
            try:
                yield
            finally:
                connection.execute(sqlalchemy.text("SELECT pg_advisory_unlock(:key)"), {"key": SCHEMA_LOCK_KEY})
    finally:
        engine.dispose()


def rdb_storage(url: str, settings: SweepSettings) -> Any:
    """An RDB storage (PostgreSQL, ...) with Optuna's own heartbeat: a trial whose worker stops beating for the grace
    period is failed and retried with the same parameters by whichever worker notices (Optuna >= 4.9 names the
    callback RetryHeartbeatStaleTrialCallback; older ones RetryFailedTrialCallback).

    Creating it creates Optuna's tables on a fresh database: under :func:`schema_lock` on PostgreSQL, elsewhere
    tried again when another worker created them at the same moment."""
    import sqlalchemy

    attempt = 1
    while True:
        try:
            with schema_lock(url):
                return _rdb_storage(url, settings)
        except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.ProgrammingError):
            if attempt == SCHEMA_ATTEMPTS:
                raise
            time.sleep(0.2 * attempt)
            attempt += 1


def _rdb_storage(url: str, settings: SweepSettings) -> Any:
    import optuna

    storages = optuna.storages
    with warnings.catch_warnings():
        # Optuna marks the heartbeat as experimental; it is what its docs recommend for many workers
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if hasattr(storages, "RetryHeartbeatStaleTrialCallback"):
            callback = storages.RetryHeartbeatStaleTrialCallback(max_retry=3)
            retry: dict[str, Any] = {"heartbeat_stale_trial_callback": callback}
        else:
            retry = {"failed_trial_callback": storages.RetryFailedTrialCallback(max_retry=3)}
        return storages.RDBStorage(
            url,
            # one engine per process (Optuna's); pre-ping replaces connections the server dropped
            engine_kwargs={"pool_pre_ping": True},
            heartbeat_interval=max(int(settings.heartbeat_interval), 1),
            grace_period=max(int(settings.grace), 2),
            **retry,
        )


# ---------------------------------------------------------------------------------------------- liveness (journal)
def _read_identity(path: str) -> str | None:
    """What a /proc entry says of this process's world (None where there is no /proc: the heartbeat decides alone)."""
    try:
        return os.readlink(path) if path.startswith("/proc/self/ns/") else Path(path).read_text().strip()
    except OSError:
        return None


WORKER = f"{socket.gethostname()}:{os.getpid()}"
# Where this worker's PID means something: a PID is only looked up by a worker of the same host, boot and PID
# namespace (a container with host networking shares the hostname, not the PIDs).
PID_NAMESPACE = _read_identity("/proc/self/ns/pid")
BOOT_ID = _read_identity("/proc/sys/kernel/random/boot_id")


class Heartbeat:
    """Writes ``heartbeat`` (a time) on the trials this process runs, every ``interval`` seconds, from a thread.

    Optuna's journal storage has no heartbeat of its own: a worker killed mid-trial leaves its trial RUNNING for
    ever. :func:`reap_dead_trials` fails such trials (and queues them again) once their heartbeat is older than the
    grace period, or at once when their worker was a process of this machine (same boot and PID namespace) that no
    longer exists.
    """

    def __init__(self, study: Any, interval: float) -> None:
        self.study, self.interval = study, interval
        self.running: set[int] = set()
        self.lock = threading.Lock()
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._beat, name="sb3_ertsq-sweep-heartbeat", daemon=True)
        self.thread.start()

    def add(self, trial: Any) -> None:
        trial.set_user_attr("worker", WORKER)
        trial.set_user_attr("worker_pid_namespace", PID_NAMESPACE)
        trial.set_user_attr("worker_boot_id", BOOT_ID)
        trial.set_user_attr("heartbeat", time.time())
        with self.lock:
            self.running.add(trial._trial_id)

    def remove(self, trial: Any) -> None:
        with self.lock:
            self.running.discard(trial._trial_id)

    def _beat(self) -> None:
        while not self.stopped.wait(self.interval):
            with self.lock:
                ids = list(self.running)
            for trial_id in ids:
                with contextlib.suppress(Exception):  # a trial that just finished cannot take attributes
                    self.study._storage.set_trial_user_attr(trial_id, "heartbeat", time.time())

    def stop(self) -> None:
        self.stopped.set()
        self.thread.join(timeout=5.0)


def worker_gone(attrs: dict[str, Any]) -> bool:
    """Whether the worker that wrote these trial attributes is known dead without waiting for its heartbeat: it ran
    on this host, in this PID namespace, and either before this machine's last boot or as a PID that no longer
    exists. A worker elsewhere, in another PID namespace, or of an older version that did not say, is not judged by
    its PID (its heartbeat decides)."""
    host, _, pid = str(attrs.get("worker", "")).rpartition(":")
    namespace, boot = attrs.get("worker_pid_namespace"), attrs.get("worker_boot_id")
    if host != socket.gethostname() or not pid.isdigit() or namespace is None or namespace != PID_NAMESPACE:
        return False
    if boot is not None and BOOT_ID is not None and boot != BOOT_ID:
        return True  # the machine rebooted since: every process of then is gone
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def reap_dead_trials(study: Any, grace: float, log: Callable[[str], None] = print) -> list[int]:
    """Fail the RUNNING trials whose worker is dead, and queue each again with its parameters and seed."""
    from optuna.trial import TrialState

    reaped = []
    now = time.time()
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        worker = trial.user_attrs.get("worker")
        beat = trial.user_attrs.get("heartbeat", trial.datetime_start.timestamp() if trial.datetime_start else now)
        dead = (worker is not None and worker != WORKER and worker_gone(trial.user_attrs)) or now - beat > grace
        if not dead:
            continue
        reason = f"its worker {worker} died (no heartbeat for {now - beat:.0f} s)"
        study._storage.set_trial_user_attr(trial._trial_id, "fail_reason", reason)
        study._storage.set_trial_user_attr(trial._trial_id, "reaped", True)
        if not study._storage.set_trial_state_values(trial._trial_id, TrialState.FAIL):
            continue  # another worker reaped it first
        study.enqueue_trial(trial.params, user_attrs={"retry_of": trial.number, "seed": trial.user_attrs.get("seed")})
        reaped.append(trial.number)
        log(f"trial {trial.number}: {reason}; failed and queued again with the same parameters")
    return reaped
