"""``sb3-ertsq train``: one run of an algorithm on an env, its model and its configuration saved, Ctrl-C included.

CleanRL-style: the arguments are one typed dataclass (:class:`TrainArgs`) whose fields carry their help text, runs are
named ``f"{env_id}__{algo}__{seed}__{int(time.time())}"`` and the run's full configuration is saved beside the model
(``<save-path>.config.yml``). Hyperparameters come from rl-zoo3-style YAML files (``sb3_ertsq/hyperparams/<algo>.yml``:
one mapping per env id of constructor keyword arguments plus ``n_timesteps``), overridden with ``-p key=value``.
The command line (:mod:`sb3_ertsq.cli`) and ``scripts/train.py`` run :func:`train`.
"""

from __future__ import annotations

import dataclasses
import datetime
import math
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from sb3_ertsq.callbacks import EpisodesToThresholdCallback, ModelCheckpointCallback, algorithm_hyperparameters
from sb3_ertsq.callbacks.defaults import DefaultLoggingCallbacks
from sb3_ertsq.core.files import atomic_write
from sb3_ertsq.core.validation import check_int, shown
from sb3_ertsq.experiment.hyperparams import (
    default_hyperparams_file,
    load_hyperparams,
    parse_overrides,
    resolve_hyperparams,
)
from sb3_ertsq.experiment.provenance import versions
from sb3_ertsq.experiment.registry import ALGORITHMS, PAPER_THRESHOLDS, ExperimentError, algorithm_class


class CLIError(ExperimentError):
    """A mistake in the command line or in a hyperparameter file (reported as a usage error)."""


def _arg(default: Any = dataclasses.MISSING, help: str = "", **argparse_kwargs: Any) -> Any:
    """A dataclass field that is also a command-line argument: its default, help text and extra argparse settings."""
    return dataclasses.field(default=default, metadata={"help": help, **argparse_kwargs})


@dataclasses.dataclass
class TrainArgs:
    """The arguments of ``sb3-ertsq train``; each field is one ``--flag`` (underscores as dashes)."""

    algo: str = _arg(help=f"the algorithm: {', '.join(ALGORITHMS)}", choices=list(ALGORITHMS))
    env: str = _arg(help="a registered env id (the built-in MazeEnv-v0, MountainCarEnv-v0, or gymnasium's)")
    hyperparams: str | None = _arg(None, "the rl-zoo3-style YAML file (default: sb3_ertsq/hyperparams/<algo>.yml)")
    params: list[str] | None = dataclasses.field(
        default=None,
        metadata={
            "help": "hyperparameter overrides key=value, values read as YAML (-p bins=[20,20] -p replacement=reward)",
            "flags": ("-p", "--params"),
            "nargs": "+",
            "action": "extend",
            "metavar": "KEY=VALUE",
        },
    )
    seed: int = _arg(0, "the seed of the model, the env and the action space")
    n_envs: int | None = _arg(None, "env copies stepped together (default: the YAML's n_envs, else 1)")
    total_timesteps: int | None = _arg(None, "env steps to learn for (default: the YAML's n_timesteps)")
    tensorboard_log: str | None = _arg(None, "the TensorBoard log folder, e.g. runs (default: no TensorBoard)")
    eval_freq: int = _arg(0, "evaluate on a separate env every this many timesteps (0: never)")
    eval_episodes: int = _arg(5, "episodes per evaluation")
    checkpoint_freq: int = _arg(100_000, "save the model to <save-path>.checkpoint.zip every this many timesteps (0: never)")
    save_path: str | None = _arg(
        None, "the model goes to <save-path>.zip, the configuration to <save-path>.config.yml (default: models/<run-name>)"
    )
    run_name: str | None = _arg(None, "the run name (default: <env>__<algo>__<seed>__<unix time>)")
    log_interval: int = _arg(4, "write the logs every this many episodes")
    stats_freq: int = _arg(1000, "record the planning, replay and tree statistics every this many calls")
    image_freq: int = _arg(10_000, "render the tree partition (2-D tree methods) every this many calls")
    episode_length_threshold: float | None = _arg(
        None,
        "log rollout/episodes_to_threshold for this episode length (default: the paper's, 600 on MountainCarEnv-v0 "
        "and 1000 on MazeEnv-v0; 0: off)",
    )
    threshold_window: int = _arg(10, "episodes averaged for rollout/episodes_to_threshold")
    stop_at_threshold: bool = _arg(False, "stop training once rollout/episodes_to_threshold is reached")
    progress_bar: bool = _arg(True, "show a progress bar")
    verbose: int = _arg(0, "0 quiet, 1 the logger's tables on stdout")


# ---------------------------------------------------------------------------------------------- envs
def check_env_id(env_id: str) -> None:
    """Raise :class:`CLIError` unless ``env_id`` is registered (``module:EnvId`` ids are left to ``gym.make``)."""
    if ":" in env_id:
        return
    try:
        gym.spec(env_id)
    except gym.error.Error as error:
        raise CLIError(f"unknown env id {env_id!r}: {error}") from error


def make_training_env(
    env_id: str, n_envs: int, seed: int, hyperparams: dict[str, Any], env_kwargs: dict[str, Any] | None = None
) -> str | VecEnv:
    """What the algorithm is given: the id itself for one copy (the built-in envs then run natively), else a VecEnv.

    Several copies of a built-in env are one compiled ``NativeVecEnv`` on the model's grid (from ``bins``/``bounds``
    in ``hyperparams``); of any other env, SB3's ``make_vec_env`` (the algorithm discretizes it).

    :param env_id: a registered env id
    :param n_envs: the number of copies
    :param seed: the seed of copy 0 (copy k gets seed + k)
    :param hyperparams: the algorithm's keyword arguments (for the grid)
    :param env_kwargs: keyword arguments of ``gym.make``
    """
    from sb3_ertsq.vec_env.native import NATIVE_VEC_ENVS

    check_env_id(env_id)
    if n_envs < 1:
        raise CLIError(f"--n-envs must be >= 1, got {n_envs}")
    if n_envs == 1 and not env_kwargs:
        return env_id
    if not env_kwargs and env_id in NATIVE_VEC_ENVS:
        from sb3_ertsq.vec_env.env_util import resolve_grid

        single = gym.make(env_id)
        try:
            grid = resolve_grid(single.observation_space, hyperparams.get("bins"), hyperparams.get("bounds"), single)
        finally:
            single.close()
        return NATIVE_VEC_ENVS[env_id](n_envs=n_envs, grid=grid, seed=seed)
    return make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs)


def make_eval_env(model: Any, env_id: str, seed: int, env_kwargs: dict[str, Any] | None = None) -> VecEnv:
    """A separate one-copy evaluation env, discretized on the model's grid, of the same VecEnv type as its training env.

    :param model: the algorithm (its grid and training env)
    :param env_id: a registered env id
    :param seed: the evaluation env's seed
    :param env_kwargs: keyword arguments of ``gym.make``
    """
    from sb3_ertsq.vec_env.env_util import make_discretized_vec_env
    from sb3_ertsq.vec_env.native import NATIVE_VEC_ENVS

    wrapped = isinstance(model.get_env(), VecEnvWrapper)
    native = env_id in NATIVE_VEC_ENVS and not env_kwargs
    source: str | VecEnv = (
        env_id if native or not (env_kwargs or wrapped) else make_vec_env(env_id, n_envs=1, seed=seed, env_kwargs=env_kwargs)
    )
    venv, _ = make_discretized_vec_env(source, grid=model.grid)
    venv.seed(seed)
    return venv


# ---------------------------------------------------------------------------------------------- configuration
def _plain(value: Any) -> Any:
    """``value`` with numpy scalars/arrays and tuples turned into plain YAML types."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def write_config(path: Path, config: dict[str, Any]) -> None:
    """Write ``config`` as YAML atomically (a temporary file beside it, then renamed over it)."""
    atomic_write(path, lambda handle: yaml.safe_dump(_plain(config), handle, sort_keys=False), text=True)


def save_base(save_path: str | None, run_name: str) -> Path:
    """``<save-path>`` without its ``.zip``: the model is ``<base>.zip``, the configuration ``<base>.config.yml``."""
    base = Path(save_path) if save_path else Path("models") / run_name
    return base.with_suffix("") if base.suffix == ".zip" else base


def check_writable(path: Path, what: str) -> None:
    """Refuse, before training, a file path that cannot be written (a folder, or a read-only place)."""
    if path.is_dir():
        raise CLIError(f"{what}: {path} is a directory; give a file path")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise CLIError(f"{what}: cannot create the folder {path.parent}: {error}") from error
    if not os.access(path.parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise CLIError(f"{what}: {path} is not writable")


def _checkpoint_record(callbacks: list[Any]) -> dict[str, Any]:
    """How many checkpoints could not be written, and the last reason (for the run's configuration file)."""
    for callback in callbacks:
        if isinstance(callback, ModelCheckpointCallback) and callback.failures:
            error = callback.last_error
            return {"checkpoint_failures": callback.failures, "checkpoint_error": f"{type(error).__name__}: {error}"}
    return {}


def fallback_paths(name: str) -> list[Path]:
    """Where a model goes when its save path fails at the end of training: the working folder, then the temp folder."""
    return [Path.cwd() / name, Path(tempfile.gettempdir()) / name]


def save_with_fallback(model: Any, path: Path) -> tuple[Path, str | None]:
    """Save ``model`` at ``path``, else at the first :func:`fallback_paths` that works; (where, the error or None)."""
    try:
        model.save(path)
        return path, None
    except OSError as error:
        for fallback in fallback_paths(path.name):
            try:
                model.save(fallback)
            except OSError:
                continue
            print(f"error: could not save {path} ({error}); the model is saved at {fallback}", file=sys.stderr)
            return fallback, f"{type(error).__name__}: {error}"
        raise


# ---------------------------------------------------------------------------------------------- training
@dataclasses.dataclass
class RunPlan:
    """What a training run will do, every input checked."""

    cls: type
    hyperparams_file: Path | None
    hyperparams: dict[str, Any]
    total_timesteps: int
    n_envs: int
    env_kwargs: dict[str, Any] | None
    run_name: str
    base: Path
    threshold: float | None

    @property
    def model_path(self) -> Path:
        return self.base.with_name(self.base.name + ".zip")

    @property
    def config_path(self) -> Path:
        return self.base.with_name(self.base.name + ".config.yml")

    @property
    def checkpoint_path(self) -> Path:
        return self.base.with_name(self.base.name + ".checkpoint.zip")


def _check_args(args: TrainArgs) -> None:
    for name in ("eval_freq", "checkpoint_freq"):
        if getattr(args, name) < 0:
            raise CLIError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    for name in ("eval_episodes", "log_interval", "stats_freq", "image_freq", "threshold_window"):
        if getattr(args, name) < 1:
            raise CLIError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.total_timesteps is not None and args.total_timesteps < 0:
        raise CLIError(f"--total-timesteps must be >= 0, got {args.total_timesteps}")
    threshold = args.episode_length_threshold
    if threshold is not None and not (math.isfinite(threshold) and threshold >= 0):
        raise CLIError(f"--episode-length-threshold must be a finite number >= 0 (0: off), got {threshold}")


def _hyperparams_file(args: TrainArgs) -> Path | None:
    if args.hyperparams is None:
        return default_hyperparams_file(args.algo)
    path = Path(args.hyperparams)
    if not path.is_file():
        raise CLIError(f"no hyperparameter file at {args.hyperparams}")
    return path


def plan_run(args: TrainArgs) -> RunPlan:
    """Check every argument and hyperparameter of ``args``; :class:`CLIError` names the first bad one."""
    _check_args(args)
    cls = algorithm_class(args.algo)
    check_env_id(args.env)
    path = _hyperparams_file(args)
    entry, notice = load_hyperparams(path, args.env)
    if notice:
        print(f"notice: {notice}", file=sys.stderr)
    hyperparams = resolve_hyperparams(cls, entry, parse_overrides(args.params or []))
    n_timesteps = hyperparams.pop("n_timesteps", None)
    yaml_n_envs = hyperparams.pop("n_envs", None)
    env_kwargs = hyperparams.pop("env_kwargs", None)
    try:
        total_timesteps = check_int(
            "total_timesteps", args.total_timesteps if args.total_timesteps is not None else n_timesteps, 0
        )
        n_envs = check_int("n_envs", args.n_envs if args.n_envs is not None else (yaml_n_envs or 1), 1)
    except (TypeError, ValueError) as error:
        hint = " (pass --total-timesteps, or n_timesteps in the hyperparameters)" if "total_timesteps" in str(error) else ""
        raise CLIError(f"{error}{hint}") from error
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        raise CLIError(f"env_kwargs must be a mapping of gym.make keyword arguments, got {shown(env_kwargs)}")
    threshold = args.episode_length_threshold
    if threshold is None:
        threshold = PAPER_THRESHOLDS.get(args.env)
    run_name = args.run_name or f"{args.env}__{args.algo}__{args.seed}__{int(time.time())}"
    plan = RunPlan(
        cls, path, hyperparams, total_timesteps, n_envs, env_kwargs, run_name, save_base(args.save_path, run_name), threshold
    )
    _check_paths(plan, args)
    return plan


def _check_paths(plan: RunPlan, args: TrainArgs) -> None:
    """Refuse, before training, names the file system would refuse when the run writes them (a name longer than it
    holds, a file where the TensorBoard folder goes)."""
    check_name_lengths(Path(plan.run_name + "_1"), "--run-name")  # SB3 names the TensorBoard run <run-name>_<n>
    for path, what in (
        (plan.model_path, "--save-path"),
        (plan.config_path, "--save-path"),
        (plan.checkpoint_path, "--save-path"),
    ):
        check_name_lengths(path, what)
    if args.tensorboard_log:
        folder = Path(args.tensorboard_log)
        check_name_lengths(folder, "--tensorboard-log")
        if folder.exists() and not folder.is_dir():
            raise CLIError(f"--tensorboard-log: {folder} is a file; give a folder (TensorBoard writes one run folder in it)")


def check_name_lengths(path: Path, what: str) -> None:
    """Refuse a path with a component longer than this file system holds (ENAMETOOLONG, NAME_MAX bytes)."""
    limit = _name_max(path)
    for part in path.parts:
        size = len(os.fsencode(part))
        if size > limit:
            raise CLIError(f"{what}: the name {shown(part, 60)} is {size} bytes long; names here hold at most {limit}")


def _name_max(path: Path) -> int:
    """NAME_MAX of the file system ``path`` goes on (of its nearest existing folder; 255 where it cannot be read)."""
    folder = path.absolute()
    while not os.path.isdir(folder) and folder != folder.parent:  # (os.path does not raise on a too long name)
        folder = folder.parent
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return 255


def build_model(plan: RunPlan, args: TrainArgs) -> Any:
    """The env and the model of ``plan``; a bad env keyword or hyperparameter is a :class:`CLIError`."""
    try:
        env = make_training_env(args.env, plan.n_envs, args.seed, plan.hyperparams, plan.env_kwargs)
        return plan.cls(
            env=env, seed=args.seed, tensorboard_log=args.tensorboard_log, verbose=args.verbose, **plan.hyperparams
        )
    except (TypeError, ValueError, gym.error.Error) as error:
        raise CLIError(f"{plan.cls.__name__} on {args.env}: {error}") from error


def build_callbacks(model: Any, plan: RunPlan, args: TrainArgs) -> tuple[list[BaseCallback], Any]:
    """The run's callbacks (logging, checkpoints, the paper's metric, evaluation) and the metric's callback."""
    callbacks: list[BaseCallback] = [
        DefaultLoggingCallbacks(
            stats_freq=args.stats_freq,
            image_freq=args.image_freq,
            hparams={"env": args.env, "seed": args.seed, "n_envs": plan.n_envs, "total_timesteps": plan.total_timesteps},
        )
    ]
    if args.checkpoint_freq > 0:
        callbacks.append(ModelCheckpointCallback(plan.checkpoint_path, freq=max(args.checkpoint_freq // plan.n_envs, 1)))
    threshold_callback = None
    if plan.threshold:
        threshold_callback = EpisodesToThresholdCallback(
            plan.threshold, window=args.threshold_window, stop_on_threshold=args.stop_at_threshold
        )
        callbacks.append(threshold_callback)
    if args.eval_freq > 0:
        eval_dir = plan.base.with_name(plan.base.name + "_eval")
        callbacks.append(
            EvalCallback(
                make_eval_env(model, args.env, args.seed + 1_000, plan.env_kwargs),
                eval_freq=max(args.eval_freq // plan.n_envs, 1),
                n_eval_episodes=args.eval_episodes,
                log_path=str(eval_dir),
                best_model_save_path=str(eval_dir),
                deterministic=True,
                verbose=args.verbose,
            )
        )
    return callbacks, threshold_callback


def run_config(model: Any, plan: RunPlan, args: TrainArgs, command: str | None) -> dict[str, Any]:
    """The run's configuration, as written beside the model before training starts."""
    return {
        "run_name": plan.run_name,
        "command": command,
        "algo": args.algo,
        "algo_class": plan.cls.__name__,
        "env": args.env,
        "hyperparams_file": str(plan.hyperparams_file.resolve()) if plan.hyperparams_file else None,
        "hyperparams_given": plan.hyperparams,
        "hyperparams": algorithm_hyperparameters(model),
        "env_kwargs": plan.env_kwargs,
        "seed": args.seed,
        "n_envs": plan.n_envs,
        "total_timesteps": plan.total_timesteps,
        "tensorboard_log": args.tensorboard_log,
        "log_interval": args.log_interval,
        "eval_freq": args.eval_freq,
        "eval_episodes": args.eval_episodes,
        "checkpoint_freq": args.checkpoint_freq,
        "episode_length_threshold": plan.threshold,
        "threshold_window": args.threshold_window,
        "model_path": str(plan.model_path),
        "working_directory": os.getcwd(),
        "versions": versions(),
        "started_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "status": "running",
    }


def _terminate_like_interrupt() -> Any:
    """While training, SIGTERM does what Ctrl-C does (learn() stops at a step's end; the model is saved)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, signal.default_int_handler)


def train(args: TrainArgs, command: str | None = None) -> Any:
    """Train as ``sb3-ertsq train`` does, save the model and its configuration, and return the model.

    Ctrl-C or SIGTERM stop training at the end of a step; the model learnt so far is saved, the configuration says
    ``status: interrupted``, and the ``KeyboardInterrupt`` goes on to the caller. If the model cannot be saved at its
    path at the end, it is saved in the working or temporary folder instead, and the configuration says where.

    :param args: the parsed arguments
    :param command: the command line, for the saved configuration
    :return: the trained model
    """
    plan = plan_run(args)
    if plan.base.is_dir():
        raise CLIError(f"--save-path: {plan.base} is a directory; the model goes to <save-path>.zip, so give a file name")
    for path, what in ((plan.model_path, "--save-path"), (plan.config_path, "the configuration file")):
        check_writable(path, what)
    model = build_model(plan, args)
    callbacks, threshold_callback = build_callbacks(model, plan, args)
    config = run_config(model, plan, args, command)
    # Written before training: a crash still leaves the configuration behind.
    write_config(plan.config_path, config)
    print(
        f"run {plan.run_name}: {plan.cls.__name__} on {args.env}, {plan.total_timesteps} timesteps; "
        f"configuration in {plan.config_path}"
    )
    start = time.perf_counter()
    status, interrupted = "finished", False
    previous_sigterm = _terminate_like_interrupt()
    try:
        model.learn(
            plan.total_timesteps,
            callback=callbacks,
            log_interval=args.log_interval,
            tb_log_name=plan.run_name,
            progress_bar=args.progress_bar,
        )
    except KeyboardInterrupt:
        status, interrupted = "interrupted", True
        print("interrupted: saving the model learnt so far", file=sys.stderr)
    except Exception as error:
        config.update({"status": "failed", "error": f"{type(error).__name__}: {error}"})
        write_config(plan.config_path, config)
        raise
    finally:
        if previous_sigterm is not None:
            signal.signal(signal.SIGTERM, previous_sigterm)
    wall_time = time.perf_counter() - start
    saved_at, save_error = save_with_fallback(model, plan.model_path)
    config.update(
        {
            "status": status,
            "model_path": str(saved_at),
            "save_error": save_error,
            **_checkpoint_record(callbacks),
            "tensorboard_run": model.logger.get_dir() if args.tensorboard_log else None,
            "result": {
                "num_timesteps": int(model.num_timesteps),
                "episodes": int(model._episode_num),
                "wall_time_s": round(wall_time, 3),
                "timesteps_per_s": round(model.num_timesteps / wall_time) if wall_time > 0 else None,
                "episodes_to_threshold": threshold_callback.episodes_to_threshold if threshold_callback else None,
            },
        }
    )
    config_path = plan.config_path if save_error is None else saved_at.with_name(plan.config_path.name)
    write_config(config_path, config)
    print(f"saved {saved_at} ({model.num_timesteps} timesteps, {model._episode_num} episodes, {wall_time:.1f} s)")
    if args.tensorboard_log:
        print(f"watch it: tensorboard --logdir {args.tensorboard_log}")
    if interrupted:
        raise KeyboardInterrupt
    return model
