"""What the command line, the scripts and the benchmarks share to run experiments.

- ``sb3_ertsq.experiment.registry``: the ``--algo`` keys, the paper's protocol and thresholds per env;
- ``sb3_ertsq.experiment.hyperparams``: rl-zoo3-style hyperparameter files and ``key=value`` overrides;
- ``sb3_ertsq.experiment.protocol``: rounds of episodes, the episodes-to-threshold metric with bootstrap CIs;
- ``sb3_ertsq.experiment.provenance``: the commit, machine and versions recorded beside results.
"""

from sb3_ertsq.experiment.hyperparams import (
    default_hyperparams_file,
    load_hyperparams,
    paper_hyperparams,
    parse_overrides,
    resolve_hyperparams,
)
from sb3_ertsq.experiment.registry import ALGORITHMS, PAPER_PROTOCOL, PAPER_THRESHOLDS, ExperimentError, algorithm_class

__all__ = [
    "ALGORITHMS",
    "PAPER_PROTOCOL",
    "PAPER_THRESHOLDS",
    "ExperimentError",
    "algorithm_class",
    "default_hyperparams_file",
    "load_hyperparams",
    "paper_hyperparams",
    "parse_overrides",
    "resolve_hyperparams",
]
