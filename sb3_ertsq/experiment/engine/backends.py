"""Where runs run: local worker processes (the default, no service needed) or a Dask distributed cluster.

Both hand each run to :func:`~sb3_ertsq.experiment.engine.execute.execute_run` and give its record back to the
dispatching process as soon as it ends (``on_record``), which writes it: a worker never writes the folder, so a
cluster's workers need no shared file system, and a worker that dies loses no finished record.

- :func:`run_local`: ``workers`` forkserver processes (one run each at a time; in this process with one worker).
  A worker process that dies stops the pool: the runs already finished are written, and ``run`` again resumes.
- :func:`run_dask`: the runs as tasks of a ``dask.distributed`` cluster at ``address`` (``dask scheduler`` and
  ``dask worker``, or a cluster that dask-jobqueue starts on SLURM or dask-kubernetes on Kubernetes). A worker that
  dies has its runs rescheduled on the others by the scheduler; a run that raises is retried ``retries`` times.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from sb3_ertsq.experiment.engine.execute import execute_run
from sb3_ertsq.experiment.engine.spec import Run
from sb3_ertsq.experiment.registry import ExperimentError

OnRecord = Callable[[Run, dict[str, Any]], None]


def run_local(runs: Sequence[Run], workers: int, on_record: OnRecord) -> None:
    """Run ``runs`` in ``workers`` local processes, calling ``on_record(run, record)`` as each one ends."""
    if workers < 1:
        raise ExperimentError(f"workers must be >= 1, got {workers}")
    if workers == 1 or len(runs) <= 1:
        for run in runs:
            on_record(run, execute_run(run))
        return
    context = multiprocessing.get_context("forkserver")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        pending: dict[Future[dict[str, Any]], Run] = {}
        queue = list(reversed(runs))
        try:
            # At most two runs per worker queued at a time: an interrupt leaves few runs to cancel.
            while queue or pending:
                while queue and len(pending) < 2 * workers:
                    run = queue.pop()
                    pending[pool.submit(execute_run, run)] = run
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    run = pending.pop(future)
                    try:
                        record = future.result()
                    except BrokenProcessPool:
                        raise ExperimentError(
                            f"a worker process died while running {run.run_id} (killed, or out of memory); the runs "
                            "that finished are recorded: run again to resume"
                        ) from None
                    on_record(run, record)
        except BaseException:
            for future in pending:
                future.cancel()
            raise


def run_dask(runs: Sequence[Run], address: str, on_record: OnRecord, retries: int = 2) -> None:
    """Run ``runs`` on the Dask cluster whose scheduler is at ``address``, calling ``on_record`` as each ends."""
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover - the experiments extra is installed wherever the tests run
        raise ExperimentError('--scheduler needs dask.distributed: pip install "sb3-ertsq[experiments]"') from None
    try:
        client = Client(address, timeout="30s")
    except (OSError, TimeoutError) as error:
        raise ExperimentError(f"cannot reach the Dask scheduler at {address}: {error}") from None
    with client:
        by_key = {run.run_id: run for run in runs}
        futures = [client.submit(execute_run, run, key=f"sb3-ertsq {run.run_id}", pure=False, retries=retries) for run in runs]
        keys = {future.key: run_id for future, run_id in zip(futures, by_key, strict=True)}
        try:
            for future in as_completed(futures):
                run = by_key[keys[future.key]]
                on_record(run, future.result())
        except BaseException:
            client.cancel(futures)
            raise
