"""Hyperparameter sweeps with Optuna, in rl-zoo3's terms (docs/sweeps.md).

- :mod:`~sb3_ertsq.experiment.sweep.samplers`: one ``sample_<algo>_params(trial)`` per algorithm;
- :mod:`~sb3_ertsq.experiment.sweep.settings`: one worker's settings (:class:`SweepSettings`);
- :mod:`~sb3_ertsq.experiment.sweep.storage`: the journal file or an RDB, and dead workers' trials;
- :mod:`~sb3_ertsq.experiment.sweep.study`: the study, its objective and :func:`run_sweep`;
- :mod:`~sb3_ertsq.experiment.sweep.results`: the results CSV, the best entry as YAML, the plots.
"""

from sb3_ertsq.experiment.sweep.results import dump_entry, write_results
from sb3_ertsq.experiment.sweep.samplers import SAMPLE_PARAMS, sample_params, sampled_names
from sb3_ertsq.experiment.sweep.settings import PRUNERS, SAMPLERS, SweepSettings
from sb3_ertsq.experiment.sweep.storage import Heartbeat, reap_dead_trials, resolve_storage
from sb3_ertsq.experiment.sweep.study import objective, run_sweep, trial_seed, trial_seeds, trial_value

__all__ = [
    "PRUNERS",
    "SAMPLERS",
    "SAMPLE_PARAMS",
    "Heartbeat",
    "SweepSettings",
    "dump_entry",
    "objective",
    "reap_dead_trials",
    "resolve_storage",
    "run_sweep",
    "sample_params",
    "sampled_names",
    "trial_seed",
    "trial_seeds",
    "trial_value",
    "write_results",
]
