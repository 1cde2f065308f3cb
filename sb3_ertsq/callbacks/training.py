"""SB3 callbacks that act on training: stop at the paper's threshold, checkpoint the model, show progress."""

from __future__ import annotations

import math
import warnings
from itertools import islice
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback, ProgressBarCallback

from sb3_ertsq.callbacks.metrics import PeriodicCallback
from sb3_ertsq.callbacks.periods import NEVER, EveryFreqCalls
from sb3_ertsq.core.validation import check_int, check_real


class EpisodesToThresholdCallback(BaseCallback):
    """Logs the paper's sample-efficiency metric: episodes until the average episode length falls to a threshold.

    After each finished episode, the mean length of the last ``window`` episodes is compared to ``threshold``;
    the first episode count at which it is <= ``threshold`` is kept in ``episodes_to_threshold`` and recorded
    as ``key`` (``rollout/episodes_to_threshold``) at every episode end from then on. The paper averages over 40
    independent rounds; within one run, ``window`` episodes play that part (``window=1``: the first episode that is
    short enough). Episode lengths come from the model's Monitor statistics (``ep_info_buffer``).

    :param threshold: the episode length to reach (600 for MountainCarEnv-v0, 1000 for MazeEnv-v0 in the paper)
    :param window: the number of most recent episodes averaged (>= 1)
    :param stop_on_threshold: stop training once the threshold is reached
    :param key: the logger key
    :param verbose: 0 silent, 1 a message when the threshold is reached
    """

    def __init__(
        self,
        threshold: float,
        window: int = 10,
        stop_on_threshold: bool = False,
        key: str = "rollout/episodes_to_threshold",
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose=verbose)
        self.threshold = check_real("threshold", threshold, -math.inf, math.inf, low_open=True, high_open=True)
        self.window = check_int("window", window, 1)
        self.stop_on_threshold = bool(stop_on_threshold)
        self.key = key
        self.episodes_to_threshold: int | None = None
        self._recent: list[float] = []
        self._episodes_seen = 0
        self._warned = False

    def _init_callback(self) -> None:
        episodes = int(getattr(self.model, "_episode_num", 0))
        if episodes < self._episodes_seen:
            # learn(reset_num_timesteps=True) restarted the episode count: so does the metric
            self.episodes_to_threshold, self._recent = None, []
        self._episodes_seen = episodes

    def on_step(self) -> bool:
        # Hot path: nothing to do unless an episode ended on this step.
        self.n_calls += 1
        if self.model._episode_num == self._episodes_seen:
            return True
        self.num_timesteps = self.model.num_timesteps
        return self._on_step()

    def calls_until_due(self) -> int:
        """Only episode ends matter (sb3_ertsq.callbacks.periods)."""
        return NEVER

    def skip_calls(self, n: int, num_timesteps: int) -> None:
        self.n_calls += n

    def _on_step(self) -> bool:
        episodes = int(self.model._episode_num)
        new = episodes - self._episodes_seen
        buffer = self.model.ep_info_buffer or ()
        lengths = [float(info["l"]) for info in islice(buffer, max(len(buffer) - new, 0), None)]
        if len(lengths) < new and not self._warned:
            warnings.warn(
                f"{type(self).__name__}: {new - len(lengths)} episode lengths were not in the model's "
                "ep_info_buffer; the count may be early",
                stacklevel=2,
            )
            self._warned = True
        first = self._episodes_seen + new - len(lengths)
        self._episodes_seen = episodes
        for index, length in enumerate(lengths, start=first + 1):
            self._recent.append(length)
            if len(self._recent) > self.window:
                del self._recent[0]
            reached = len(self._recent) == self.window and sum(self._recent) / self.window <= self.threshold
            if self.episodes_to_threshold is None and reached:
                self.episodes_to_threshold = index
                if self.verbose >= 1:
                    print(
                        f"Average length of the last {self.window} episodes <= {self.threshold:g} "
                        f"after {index} episodes ({self.num_timesteps} timesteps)"
                    )
        if self.episodes_to_threshold is not None:
            self.logger.record(self.key, self.episodes_to_threshold)
            if self.stop_on_threshold:
                return False
        return True


class ModelCheckpointCallback(PeriodicCallback):
    """Saves the model to one file every ``freq`` calls (atomically, replacing the previous checkpoint).

    Unlike SB3's ``CheckpointCallback`` (one new file per checkpoint, a test on every call), this keeps one file, the
    latest state: a crash or a kill loses at most ``freq`` calls of learning.

    A checkpoint that cannot be written (a full disk, a folder removed) is a warning, not the end of the run: the
    previous checkpoint stays as it was (saves are atomic), training goes on, and the next checkpoint tries again.

    :param path: the checkpoint file
    :param freq: save every ``freq`` calls (one call per ``env.step()``, i.e. ``n_envs`` timesteps)
    :param verbose: 0 silent, 1 a line per checkpoint
    """

    def __init__(self, path: str | Path, freq: int, verbose: int = 0) -> None:
        super().__init__(freq=freq, verbose=verbose)
        self.path = Path(path)
        self.saved_at: int | None = None
        self.failures = 0
        self.last_error: OSError | None = None

    def _on_step(self) -> bool:
        try:
            self.model.save(self.path)
        except OSError as error:
            self.failures += 1
            self.last_error = error
            kept = f"the checkpoint of {self.saved_at} timesteps is kept" if self.saved_at is not None else "none is kept"
            warnings.warn(
                f"checkpoint at {self.num_timesteps} timesteps not written to {self.path} ({error}); training goes on, {kept}",
                RuntimeWarning,
                stacklevel=2,
            )
            return True
        self.saved_at = self.num_timesteps
        if self.verbose >= 1:
            print(f"checkpoint: {self.path} at {self.num_timesteps} timesteps")
        return True


class PeriodicProgressBarCallback(EveryFreqCalls, ProgressBarCallback):
    """SB3's progress bar (tqdm + rich), advanced every ``freq`` calls instead of every call.

    :param freq: update the bar every ``freq`` calls (>= 1)
    """

    def __init__(self, freq: int = 1000) -> None:
        super().__init__()
        self.freq = check_int("freq", freq, 1)
        self._shown = 0

    def _on_training_start(self) -> None:
        with warnings.catch_warnings():
            # tqdm flags its rich front end, which SB3's bar uses, as experimental on every bar it draws
            warnings.filterwarnings("ignore", message="rich is experimental")
            super()._on_training_start()
        self._shown = self.model.num_timesteps

    def on_step(self) -> bool:
        self.n_calls += 1
        if self.n_calls % self.freq:
            return True
        return self._on_step()

    def _on_step(self) -> bool:
        now = self.model.num_timesteps
        self.pbar.update(now - self._shown)
        self._shown = now
        return True

    def _on_training_end(self) -> None:
        self._on_step()
        super()._on_training_end()
