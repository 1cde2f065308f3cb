"""The ``sb3-ertsq`` command: ``sb3-ertsq train --algo ertsq --env MazeEnv-v0 --tensorboard-log runs``, and
``sb3-ertsq compile``, which compiles the kernels ahead of time (:mod:`sb3_ertsq.precompile`).

CleanRL-style: the arguments are one typed dataclass (:class:`TrainArgs`) whose fields carry their help text, runs are
named ``f"{env_id}__{algo}__{seed}__{int(time.time())}"`` and the run's full configuration is saved beside the model
(``<save-path>.config.yml``). Hyperparameters come from rl-zoo3-style YAML files (``sb3_ertsq/hyperparams/<algo>.yml``:
one mapping per env id of constructor keyword arguments plus ``n_timesteps``), overridden with ``-p key=value``.
``scripts/train.py`` runs the same code.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import math
import os
import shlex
import signal
import sys
import tempfile
import threading
import time
import types
import typing
from collections.abc import Sequence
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
from sb3_ertsq.core.validation import check_int
from sb3_ertsq.experiment.hyperparams import (
    default_hyperparams_file,
    load_hyperparams,
    parse_overrides,
    resolve_hyperparams,
)
from sb3_ertsq.experiment.provenance import versions
from sb3_ertsq.experiment.registry import ALGORITHMS, PAPER_THRESHOLDS, ExperimentError, algorithm_class

TRAIN_DESCRIPTION = (
    "Train an algorithm on an env with the hyperparameters of sb3_ertsq/hyperparams/<algo>.yml; save the model and its "
    "configuration. What is logged to TensorBoard: docs/tensorboard.md."
)

COMPILE_DESCRIPTION = (
    "Compile the numba kernels of the built-in algorithms and envs into the package's cache folder, so that the first "
    "learn() loads them instead of compiling (make install runs it; docs/benchmarks.md, cold start)."
)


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


def _field_type(hint: Any) -> type:
    """The scalar type of a field's type hint such as ``int | None``."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        hint = next(arg for arg in typing.get_args(hint) if arg is not type(None))
    return typing.get_origin(hint) or hint


def add_dataclass_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """One argument per field of the dataclass ``cls``: its help, type and default (bools as ``--x/--no-x``)."""
    hints = typing.get_type_hints(cls)
    for field in dataclasses.fields(cls):
        meta = dict(field.metadata)
        flags = meta.pop("flags", (f"--{field.name.replace('_', '-')}",))
        kind = _field_type(hints[field.name])
        required = field.default is dataclasses.MISSING
        kwargs: dict[str, Any] = {"dest": field.name, **meta}
        if required:
            kwargs["required"] = True
        else:
            kwargs["default"] = field.default
        if kind is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif kind is not list:
            kwargs["type"] = kind
        if not required and kind is not bool and kwargs["default"] not in (None, []):
            kwargs["help"] = f"{kwargs['help']} (default: {kwargs['default']})"
        parser.add_argument(*flags, **kwargs)


def build_parser(prog: str = "sb3-ertsq") -> argparse.ArgumentParser:
    """The ``sb3-ertsq`` parser with its ``train`` subcommand."""
    from sb3_ertsq.version import __version__

    parser = argparse.ArgumentParser(prog=prog, description="Train and inspect sb3_ertsq's tabular algorithms.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    train = commands.add_parser("train", help="train an algorithm on an env", description=TRAIN_DESCRIPTION)
    add_dataclass_arguments(train, TrainArgs)
    # usage errors found after parsing are reported by the subcommand's parser
    train.set_defaults(command_parser=train)
    compile_kernels = commands.add_parser("compile", help="compile the kernels ahead of time", description=COMPILE_DESCRIPTION)
    compile_kernels.add_argument(
        "--algo", action="append", choices=list(ALGORITHMS), help="an algorithm to compile for (repeatable; default: all)"
    )
    compile_kernels.add_argument(
        "--gym-env",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also compile the fast path of gymnasium envs (default: True)",
    )
    compile_kernels.set_defaults(command_parser=compile_kernels)
    add_sweep_arguments(commands.add_parser("sweep", help="tune hyperparameters with Optuna", description=SWEEP_DESCRIPTION))
    add_enjoy_arguments(
        commands.add_parser("enjoy", help="watch a trained agent, or record it", description=ENJOY_DESCRIPTION)
    )
    add_plot_arguments(
        commands.add_parser("plot", help="plot learning curves, or a model's tree", description=PLOT_DESCRIPTION)
    )
    return parser


PLOT_DESCRIPTION = (
    "Learning curves of run folders (Monitor CSVs or TensorBoard event files; each folder one line, its runs the seeds: "
    "mean and 95% band), or with --tree a saved model's partition and greedy policy, as PNG."
)


def add_plot_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``plot`` flags."""
    parser.add_argument("-f", "--folders", nargs="+", default=[], help="run folders, one line each")
    parser.add_argument("--x", default="timesteps", choices=["timesteps", "episodes"], help="the x-axis")
    parser.add_argument("--y", default="length", choices=["length", "reward"], help="episode length or return")
    parser.add_argument("--window", type=int, default=10, help="Monitor curves: a trailing mean over this many episodes")
    parser.add_argument("--labels", nargs="+", default=None, help="one name per folder (default: the folder names)")
    parser.add_argument("--tree", default=None, metavar="MODEL", help="a saved model: draw its partition and greedy policy")
    parser.add_argument("--algo", default=None, choices=list(ALGORITHMS), help="with --tree: the model's algorithm")
    parser.add_argument("--env", default=None, help="with --tree: the env (arrows for the built-in envs' actions)")
    parser.add_argument("-o", "--out", required=True, help="the PNG to write")
    parser.set_defaults(command_parser=parser)


def _run_plot(namespace: argparse.Namespace) -> int:
    from sb3_ertsq.experiment.plot import plot_curves, plot_tree

    parser = namespace.command_parser
    if namespace.tree is not None and (namespace.folders or namespace.algo is None):
        parser.error("--tree takes a model and --algo, not -f folders")
    if namespace.tree is None and not namespace.folders:
        parser.error("give run folders with -f, or a model with --tree")
    try:
        if namespace.tree is not None:
            plot_tree(algorithm_class(namespace.algo).load(namespace.tree), namespace.out, env_id=namespace.env)
        else:
            curves = plot_curves(
                namespace.folders, namespace.out, namespace.x, namespace.y, namespace.window, namespace.labels
            )
            for label, (x, mean, _) in curves.items():
                print(f"{label}: {len(x)} points, last {namespace.y} {mean[-1]:.6g} at {namespace.x} {x[-1]:.6g}")
    except (CLIError, ExperimentError) as error:
        parser.error(str(error))
    print(f"wrote {namespace.out}")
    return 0


ENJOY_DESCRIPTION = (
    "Load a trained model and run it: print each episode's return and length, render it where a display exists, "
    "and with --record write an animated GIF (rl-zoo3's enjoy)."
)


def add_enjoy_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``enjoy`` flags (rl-zoo3's names where it has them)."""
    parser.add_argument("--algo", required=True, choices=list(ALGORITHMS))
    parser.add_argument("--env", required=True, help="a registered env id")
    parser.add_argument("-f", "--folder", required=True, help="the model: a .zip, its save path, or a folder holding it")
    parser.add_argument("-n", "--n-timesteps", type=int, default=1000, help="env steps to run")
    parser.add_argument("--stochastic", action="store_true", help="ε-greedy actions (default: greedy)")
    parser.add_argument(
        "--deterministic", action="store_true", help="greedy actions (the default for these off-policy algorithms)"
    )
    parser.add_argument("--no-render", action="store_true", help="do not render")
    parser.add_argument("--seed", type=int, default=0, help="the seed of the env's first reset")
    parser.add_argument("--record", default=None, metavar="OUT.gif", help="write the frames as an animated GIF")
    parser.add_argument("--show-tree", action="store_true", help="maze: draw the model's tree leaves under the path")
    parser.add_argument("--frame-skip", type=int, default=1, help="record every k-th frame (smaller GIFs)")
    parser.set_defaults(command_parser=parser)


def _run_enjoy(namespace: argparse.Namespace) -> int:
    from sb3_ertsq.experiment.enjoy import EnjoySettings, enjoy

    if namespace.stochastic and namespace.deterministic:
        namespace.command_parser.error("--stochastic and --deterministic exclude each other")
    try:
        check_env_id(namespace.env)
        enjoy(
            EnjoySettings(
                algo=namespace.algo,
                env=namespace.env,
                folder=namespace.folder,
                n_timesteps=namespace.n_timesteps,
                deterministic=not namespace.stochastic,
                render=not namespace.no_render,
                seed=namespace.seed,
                record=namespace.record,
                show_tree=namespace.show_tree,
                frame_skip=namespace.frame_skip,
            )
        )
    except (CLIError, ExperimentError) as error:
        namespace.command_parser.error(str(error))
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    return 0


SWEEP_DESCRIPTION = (
    "Tune an algorithm's hyperparameters with Optuna, rl-zoo3 style. Run the same command in several processes or on "
    "several machines with the same --study-name and --storage to share one study (docs/sweeps.md)."
)


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``sweep`` flags (rl-zoo3's names where it has them)."""
    parser.add_argument("--algo", required=True, choices=list(ALGORITHMS))
    parser.add_argument("--env", required=True, help="a registered env id")
    parser.add_argument("--n-trials", type=int, default=10, help="trials this worker runs")
    parser.add_argument("--max-total-trials", type=int, default=None, help="finished trials of the whole study")
    parser.add_argument("--n-jobs", type=int, default=1, help="trials run at once in this process (threads)")
    parser.add_argument("--study-name", default=None, help="default: <algo>_<env>")
    parser.add_argument(
        "--storage", default=None, help="a .log journal file (default: <output-dir>/study.log) or an Optuna URL"
    )
    parser.add_argument("--n-timesteps", type=int, default=50_000, help="the budget of each trial")
    parser.add_argument("--n-evaluations", type=int, default=5, help="intermediate reports per trial (for pruning)")
    parser.add_argument("--n-eval-episodes", type=int, default=5, help="greedy episodes per evaluation (other envs)")
    parser.add_argument("--sampler", default="tpe", choices=["tpe", "random"])
    parser.add_argument("--pruner", default="median", choices=["median", "halving", "none"])
    parser.add_argument("--n-startup-trials", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0, help="the study seed; trial k learns from a seed derived from it and k")
    parser.add_argument("--output-dir", default="sweeps", help="trials.csv, the best entry <algo>.yml, the journal")
    parser.add_argument(
        "--heartbeat-interval", type=float, default=10.0, help="seconds between a running trial's signs of life"
    )
    parser.add_argument(
        "--grace-period", type=float, default=None, help="a trial silent this long is dead and retried (default: 3 beats)"
    )
    parser.add_argument(
        "-p", "--params", nargs="*", metavar="KEY=VALUE", default=[], help="settings every trial gets (e.g. bins=20)"
    )
    parser.add_argument(
        "--search",
        nargs="*",
        metavar="KEY=[CHOICES]",
        default=[],
        help="a categorical parameter to search besides the algorithm's own (e.g. 'bins=[6, 10, 20]')",
    )
    parser.set_defaults(command_parser=parser)


def _run_sweep(namespace: argparse.Namespace) -> int:
    from sb3_ertsq.experiment.sweep import SweepSettings, run_sweep

    try:
        check_env_id(namespace.env)
        settings = SweepSettings(
            algo=namespace.algo,
            env=namespace.env,
            n_trials=namespace.n_trials,
            max_total_trials=namespace.max_total_trials,
            n_jobs=namespace.n_jobs,
            study_name=namespace.study_name,
            storage=namespace.storage,
            n_timesteps=namespace.n_timesteps,
            n_evaluations=namespace.n_evaluations,
            n_eval_episodes=namespace.n_eval_episodes,
            sampler=namespace.sampler,
            pruner=namespace.pruner,
            n_startup_trials=namespace.n_startup_trials,
            seed=namespace.seed,
            output_dir=namespace.output_dir,
            fixed=parse_overrides(namespace.params),
            search=parse_overrides(namespace.search),
            heartbeat_interval=namespace.heartbeat_interval,
            grace_period=namespace.grace_period,
        )
    except (CLIError, ExperimentError) as error:
        namespace.command_parser.error(str(error))
    try:
        run_sweep(settings)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    return 0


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
        raise CLIError(f"env_kwargs must be a mapping of gym.make keyword arguments, got {env_kwargs!r}")
    threshold = args.episode_length_threshold
    if threshold is None:
        threshold = PAPER_THRESHOLDS.get(args.env)
    run_name = args.run_name or f"{args.env}__{args.algo}__{args.seed}__{int(time.time())}"
    return RunPlan(
        cls, path, hyperparams, total_timesteps, n_envs, env_kwargs, run_name, save_base(args.save_path, run_name), threshold
    )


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


# The exit status of a run stopped by Ctrl-C or SIGTERM (128 + SIGINT, as shells report it)
EXIT_INTERRUPTED = 130


def _run_train(parser: argparse.ArgumentParser, namespace: argparse.Namespace, command: str) -> int:
    values = {field.name: getattr(namespace, field.name) for field in dataclasses.fields(TrainArgs)}
    try:
        train(TrainArgs(**values), command=command)
    except ExperimentError as error:
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    return 0


def _run_compile(namespace: argparse.Namespace) -> int:
    from sb3_ertsq.precompile import precompile

    try:
        precompile(namespace.algo, gym_env=namespace.gym_env, log=lambda line: print(line, flush=True))
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    return 0


def main(argv: Sequence[str] | None = None, prog: str = "sb3-ertsq") -> int:
    """The ``sb3-ertsq`` console command (``sb3-ertsq train ...``, ``sb3-ertsq compile``).

    :param argv: the arguments after the program name (default: ``sys.argv[1:]``)
    :param prog: the program name shown in messages and in the saved command line
    :return: the exit status (usage errors exit with status 2, as argparse does)
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(prog)
    namespace = parser.parse_args(argv)
    if namespace.command == "compile":
        return _run_compile(namespace)
    if namespace.command == "sweep":
        return _run_sweep(namespace)
    if namespace.command == "enjoy":
        return _run_enjoy(namespace)
    if namespace.command == "plot":
        return _run_plot(namespace)
    return _run_train(namespace.command_parser, namespace, shlex.join([prog, *argv]))


def train_main(argv: Sequence[str] | None = None, prog: str = "train.py") -> int:
    """``sb3-ertsq train`` as a program of its own (``python scripts/train.py ...``).

    :param argv: the arguments after the program name (default: ``sys.argv[1:]``)
    :param prog: the program name shown in messages and in the saved command line
    :return: the exit status
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog=prog, description=TRAIN_DESCRIPTION)
    add_dataclass_arguments(parser, TrainArgs)
    return _run_train(parser, parser.parse_args(argv), shlex.join([prog, *argv]))


__all__ = [
    "CLIError",
    "TrainArgs",
    "build_parser",
    "main",
    "train",
    "train_main",
]


if __name__ == "__main__":
    sys.exit(main())
