"""sb3_ertsq: ERTS-Q (tree-structured model learning + experience replay for Q-learning) and its baselines,
as Stable-Baselines3 algorithms.

Importing the package registers ``MazeEnv-v0`` and ``MountainCarEnv-v0`` with gymnasium, and asks the
``forkserver`` start method (SB3's ``SubprocVecEnv`` default) to preload this package, so the ids are known inside
``SubprocVecEnv`` workers too — from scripts, notebooks and pytest alike.
"""

import multiprocessing
import multiprocessing.forkserver

from sb3_ertsq.callbacks import (
    EpisodesToThresholdCallback,
    HParamCallback,
    LearnerStatsCallback,
    TreePartitionImageCallback,
)
from sb3_ertsq.common.default_callbacks import default_logging_callbacks
from sb3_ertsq.common.discretizer import DiscretizeObservation, UniformGrid
from sb3_ertsq.common.faults import NonFiniteValueError
from sb3_ertsq.common.model_file import DamagedModelFileError
from sb3_ertsq.common.precompile import precompile
from sb3_ertsq.dyna_q import DynaQ
from sb3_ertsq.envs import register_envs
from sb3_ertsq.er_q_learning import ERQLearning
from sb3_ertsq.erts_q import ERTSQ
from sb3_ertsq.prioritized_erts_q import PrioritizedERTSQ
from sb3_ertsq.q_learning import QLearning
from sb3_ertsq.tree_dyna_q import TreeDynaQ
from sb3_ertsq.version import __version__

register_envs()


def _preload_in_forkserver() -> None:
    # Workers forked from the forkserver inherit its imports; without this, gym.make("MazeEnv-v0") raises
    # NameNotFound there (the registry lives in this package, which the workers never import).
    forkserver = multiprocessing.forkserver._forkserver
    preload = list(getattr(forkserver, "_preload_modules", ["__main__"]))
    if __name__ not in preload:
        multiprocessing.set_forkserver_preload([*preload, __name__])


_preload_in_forkserver()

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
