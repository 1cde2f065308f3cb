"""The experiment engine (docs/experiments.md): a spec's (method, env, seed) runs, one record each, on local worker
processes or a Dask cluster, and reports with paired statistics.

- ``sb3_ertsq.experiment.engine.spec``: the spec file, checked (``load_spec``);
- ``sb3_ertsq.experiment.engine.execute``: one run, learnt and evaluated, as a record;
- ``sb3_ertsq.experiment.engine.records``: the experiment folder: records written whole, read back, packed;
- ``sb3_ertsq.experiment.engine.backends``: local processes or Dask;
- ``sb3_ertsq.experiment.engine.runner``: ``sb3-ertsq experiment run``, resuming (``run_experiment``);
- ``sb3_ertsq.experiment.engine.metrics``: the per-run and pooled metrics;
- ``sb3_ertsq.experiment.engine.results``: one env's records paired by seed, one row of a paired table;
- ``sb3_ertsq.experiment.engine.figures``: the report's plots;
- ``sb3_ertsq.experiment.engine.analysis``: ``sb3-ertsq experiment report`` (``report_experiment``).
"""

from sb3_ertsq.experiment.engine.records import pack, read_records
from sb3_ertsq.experiment.engine.runner import RunSummary, run_experiment
from sb3_ertsq.experiment.engine.spec import ExperimentSpec, Run, load_spec, parse_spec

__all__ = [
    "ExperimentSpec",
    "Run",
    "RunSummary",
    "load_spec",
    "pack",
    "parse_spec",
    "read_records",
    "run_experiment",
]
