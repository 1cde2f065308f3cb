"""The names experiments use: ``--algo`` keys of the algorithms, and the paper's protocol per built-in env."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sb3_ertsq.common.base_class import TabularAlgorithm
from sb3_ertsq.common.model_file import DamagedModelFileError, WrongAlgorithmError
from sb3_ertsq.dyna_q import DynaQ
from sb3_ertsq.er_q_learning import ERQLearning
from sb3_ertsq.erts_q import ERTSQ
from sb3_ertsq.prioritized_erts_q import PrioritizedERTSQ
from sb3_ertsq.q_learning import QLearning
from sb3_ertsq.tree_dyna_q import TreeDynaQ

# --algo key -> class; the key is also the name of the algorithm's hyperparameter file (<key>.yml)
ALGORITHMS: dict[str, type[TabularAlgorithm]] = {
    "qlearning": QLearning,
    "erqlearning": ERQLearning,
    "dynaq": DynaQ,
    "treedynaq": TreeDynaQ,
    "ertsq": ERTSQ,
    "prioritizedertsq": PrioritizedERTSQ,
}


@dataclass(frozen=True)
class Protocol:
    """The paper's evaluation protocol on one env (section 4).

    :param threshold: the episode length the paper's metric counts episodes to (Figs. 9 and 12)
    :param max_episode_steps: the episode cap
    :param episodes: episodes per round
    :param rounds: independent rounds averaged
    """

    threshold: float
    max_episode_steps: int
    episodes: int
    rounds: int = 40


PAPER_PROTOCOL = {
    "MountainCarEnv-v0": Protocol(threshold=600.0, max_episode_steps=2000, episodes=200),
    "MazeEnv-v0": Protocol(threshold=1000.0, max_episode_steps=5000, episodes=500),
}
# The paper's episode-length thresholds (section 4): 600 steps on the mountain car, 1000 in the maze.
PAPER_THRESHOLDS = {env_id: protocol.threshold for env_id, protocol in PAPER_PROTOCOL.items()}


class ExperimentError(ValueError):
    """A mistake in an experiment's settings: an unknown algorithm, a bad hyperparameter file or override."""


def algorithm_class(key: str) -> type[TabularAlgorithm]:
    """The class of an ``--algo`` key (``"ertsq"`` -> :class:`~sb3_ertsq.ERTSQ`)."""
    if key not in ALGORITHMS:
        raise ExperimentError(f"unknown algorithm {key!r}; choose one of {', '.join(ALGORITHMS)}")
    return ALGORITHMS[key]


def load_model(key: str, path: str | Path) -> TabularAlgorithm:
    """The model at ``path``, loaded by the class of ``key``; a file of another algorithm, a damaged or a missing
    file is an :class:`ExperimentError` saying which (``--algo`` to pass, for the first)."""
    cls = algorithm_class(key)
    try:
        return cls.load(path)
    except WrongAlgorithmError as error:
        keys = [name for name, other in ALGORITHMS.items() if other.__name__ == error.held]
        hint = f": pass --algo {keys[0]}" if keys else ""
        raise ExperimentError(f"{path} holds a model of {error.held}, not of {cls.__name__} (--algo {key}){hint}") from None
    except (DamagedModelFileError, FileNotFoundError, IsADirectoryError, PermissionError) as error:
        raise ExperimentError(str(error)) from None
