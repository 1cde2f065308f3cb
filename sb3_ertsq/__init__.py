"""sb3_ertsq: ERTS-Q (tree-structured model learning + experience replay for Q-learning) and its baselines,
as Stable-Baselines3 algorithms.

Importing the package installs numba's source-keyed cache (before any kernel is compiled), registers ``MazeEnv-v0``
and ``MountainCarEnv-v0`` with gymnasium, and asks the ``forkserver`` start method (SB3's ``SubprocVecEnv`` default)
to preload the package, so the ids are known inside ``SubprocVecEnv`` workers too. The algorithms and the other names
below are imported on first use, so that a process needing only the compiled kernels (the planner process) does not
import Stable-Baselines3 and torch.
"""

from __future__ import annotations

import importlib
import multiprocessing
from typing import TYPE_CHECKING, Any

from sb3_ertsq.core import numba_cache

numba_cache.install()

from sb3_ertsq.envs import register_envs  # noqa: E402
from sb3_ertsq.version import __version__  # noqa: E402

register_envs()
# The forkserver's default preload plus this package (the public API replaces the list; a script that sets its own
# list after importing sb3_ertsq should name "sb3_ertsq" in it).
multiprocessing.set_forkserver_preload(["__main__", __name__])

# name -> the module that defines it, imported on first access
_EXPORTS = {
    "ERTSQ": "sb3_ertsq.erts_q",
    "TreeDynaQ": "sb3_ertsq.tree_dyna_q",
    "PrioritizedERTSQ": "sb3_ertsq.prioritized_erts_q",
    "DynaQ": "sb3_ertsq.dyna_q",
    "ERQLearning": "sb3_ertsq.er_q_learning",
    "QLearning": "sb3_ertsq.q_learning",
    "EpisodesToThresholdCallback": "sb3_ertsq.callbacks",
    "HParamCallback": "sb3_ertsq.callbacks",
    "LearnerStatsCallback": "sb3_ertsq.callbacks",
    "TreePartitionImageCallback": "sb3_ertsq.callbacks",
    "default_logging_callbacks": "sb3_ertsq.callbacks",
    "DiscretizeObservation": "sb3_ertsq.representation",
    "UniformGrid": "sb3_ertsq.representation",
    "NonFiniteValueError": "sb3_ertsq.core.faults",
    "DamagedModelFileError": "sb3_ertsq.common.model_file",
    "precompile": "sb3_ertsq.precompile",
}

if TYPE_CHECKING:
    from sb3_ertsq.callbacks import (
        EpisodesToThresholdCallback,
        HParamCallback,
        LearnerStatsCallback,
        TreePartitionImageCallback,
        default_logging_callbacks,
    )
    from sb3_ertsq.common.model_file import DamagedModelFileError
    from sb3_ertsq.core.faults import NonFiniteValueError
    from sb3_ertsq.dyna_q import DynaQ
    from sb3_ertsq.er_q_learning import ERQLearning
    from sb3_ertsq.erts_q import ERTSQ
    from sb3_ertsq.precompile import precompile
    from sb3_ertsq.prioritized_erts_q import PrioritizedERTSQ
    from sb3_ertsq.q_learning import QLearning
    from sb3_ertsq.representation import DiscretizeObservation, UniformGrid
    from sb3_ertsq.tree_dyna_q import TreeDynaQ


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})


__all__ = [
    "ERTSQ",
    "DamagedModelFileError",
    "DiscretizeObservation",
    "DynaQ",
    "ERQLearning",
    "EpisodesToThresholdCallback",
    "HParamCallback",
    "LearnerStatsCallback",
    "NonFiniteValueError",
    "PrioritizedERTSQ",
    "QLearning",
    "TreeDynaQ",
    "TreePartitionImageCallback",
    "UniformGrid",
    "__version__",
    "default_logging_callbacks",
    "precompile",
]
