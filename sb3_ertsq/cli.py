"""The ``sb3-ertsq`` command: its subcommands' parsers, each handing its arguments to the code that does the work.

``train`` (:mod:`sb3_ertsq.experiment.train`), ``compile`` (:mod:`sb3_ertsq.precompile`), ``sweep``
(:mod:`sb3_ertsq.experiment.sweep`), ``enjoy`` (:mod:`sb3_ertsq.experiment.enjoy`), ``plot``
(:mod:`sb3_ertsq.experiment.plot`) and ``experiment`` (:mod:`sb3_ertsq.experiment.engine`). Mistakes found after
parsing are reported as usage errors of the subcommand.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from sb3_ertsq.experiment.hyperparams import (
    parse_overrides,
)
from sb3_ertsq.experiment.registry import ALGORITHMS, ExperimentError, load_model
from sb3_ertsq.experiment.train import CLIError, TrainArgs, check_env_id, train

TRAIN_DESCRIPTION = (
    "Train an algorithm on an env with the hyperparameters of sb3_ertsq/hyperparams/<algo>.yml; save the model and its "
    "configuration. What is logged to TensorBoard: docs/tensorboard.md."
)

COMPILE_DESCRIPTION = (
    "Compile the numba kernels of the built-in algorithms and envs into the package's cache folder, so that the first "
    "learn() loads them instead of compiling (make install runs it; docs/benchmarks.md, cold start)."
)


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
    add_experiment_arguments(
        commands.add_parser(
            "experiment", help="run a spec's runs, report them with paired statistics", description=EXPERIMENT_DESCRIPTION
        )
    )
    return parser


EXPERIMENT_DESCRIPTION = (
    "Run the (method, env, seed) runs of a spec file (experiments/*.yml), one record per run, resuming where a run "
    "stopped, on local worker processes or a Dask cluster; report them with paired statistics (docs/experiments.md)."
)


def add_experiment_arguments(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    run = actions.add_parser("run", help="run the spec's runs that have no record yet", description=EXPERIMENT_DESCRIPTION)
    run.add_argument("spec", type=Path, help="the spec file (YAML)")
    run.add_argument("--out", type=Path, required=True, help="the experiment folder: spec.yml, records/, log.txt")
    run.add_argument("--methods", nargs="+", default=None, help="only these methods of the spec (its keys)")
    run.add_argument("--envs", nargs="+", default=None, help="only these envs of the spec")
    run.add_argument("--seeds", type=int, default=None, help="only the spec's first N seeds")
    run.add_argument("--workers", type=int, default=1, help="local worker processes (default: 1)")
    run.add_argument(
        "--scheduler", default=None, help="the address of a Dask scheduler (tcp://host:8786): run there, not locally"
    )
    run.set_defaults(command_parser=run)
    report = actions.add_parser("report", help="tables and plots of an experiment folder's records")
    report.add_argument("folder", type=Path, help="an experiment folder (written by experiment run)")
    report.add_argument("--reference", default=None, help="the method the others are compared with (default: the spec's)")
    report.add_argument(
        "--output",
        type=Path,
        default=None,
        help="a folder for report.md, report.json and img/ (default: the experiment folder), or PAGE.md: that page, "
        "PAGE.json and img/ beside it",
    )
    report.add_argument(
        "--allow-tuning-seeds",
        action="store_true",
        help="report records whose seeds the spec's tuning_seeds lists (refused by default)",
    )
    report.set_defaults(command_parser=report)
    pack = actions.add_parser("pack", help="pack the records into records.jsonl.gz (byte-reproducible)")
    pack.add_argument("folder", type=Path, help="an experiment folder")
    pack.set_defaults(command_parser=pack)


def _run_experiment(namespace: argparse.Namespace) -> int:
    from sb3_ertsq.experiment.engine import load_spec, pack, run_experiment

    try:
        if namespace.action == "run":
            spec = load_spec(namespace.spec).narrowed(namespace.methods, namespace.envs, namespace.seeds)
            run_experiment(spec, namespace.out, workers=namespace.workers, scheduler=namespace.scheduler)
        elif namespace.action == "report":
            from sb3_ertsq.experiment.engine.analysis import report_experiment

            written = report_experiment(
                namespace.folder, namespace.output, namespace.reference, allow_tuning_seeds=namespace.allow_tuning_seeds
            )
            print(f"wrote {written}")
        else:
            path, count = pack(namespace.folder)
            print(f"packed {count} records into {path}")
    except ExperimentError as error:
        usage_error(namespace.command_parser, error)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    return 0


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
    parser.add_argument("--env", default=None, help="with --tree: the env to draw (default: the model's own)")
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
            plot_tree(load_model(namespace.algo, namespace.tree), namespace.out, env_id=namespace.env)
        else:
            curves = plot_curves(
                namespace.folders, namespace.out, namespace.x, namespace.y, namespace.window, namespace.labels
            )
            for label, (x, mean, _) in curves.items():
                print(f"{label}: {len(x)} points, last {namespace.y} {mean[-1]:.6g} at {namespace.x} {x[-1]:.6g}")
    except (CLIError, ExperimentError) as error:
        usage_error(parser, error)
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
    parser.add_argument(
        "--allow-other-env",
        action="store_true",
        help="run the model on --env though it learned on another env (the spaces must still match)",
    )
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
                allow_other_env=namespace.allow_other_env,
            )
        )
    except (CLIError, ExperimentError) as error:
        usage_error(namespace.command_parser, error)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    return 0


SWEEP_DESCRIPTION = (
    "Tune an algorithm's hyperparameters with Optuna, rl-zoo3 style. Run the same command in several processes or on "
    "several machines with the same --study-name and --storage to share one study (docs/sweeps.md)."
)


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``sweep`` flags (rl-zoo3's names where it has them)."""
    parser.add_argument("--algo", default=None, choices=list(ALGORITHMS), help="the algorithm (required to sweep)")
    parser.add_argument("--env", default=None, help="a registered env id (required to sweep)")
    parser.add_argument(
        "--repair-storage",
        action="store_true",
        help="rewrite the journal file (--storage, default <output-dir>/study.log) keeping every complete record, "
        "the original copied aside, then exit; run it with the study's workers stopped",
    )
    parser.add_argument(
        "--continue",
        dest="continue_study",
        action="store_true",
        help="go on with a study whose trials ran with another budget, evaluation, seed, -p or search space",
    )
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
    parser.add_argument(
        "--seeds-per-trial", type=int, default=1, help="seeds each trial learns from; its value is the mean of their scores"
    )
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
        "--env-kwargs",
        nargs="*",
        metavar="KEY=VALUE",
        default=[],
        help="keyword arguments of gym.make (e.g. max_episode_steps=100 for an env without a time limit)",
    )
    parser.add_argument(
        "--search",
        nargs="*",
        metavar="KEY=[CHOICES]",
        default=[],
        help="a categorical parameter to search (e.g. 'bins=[6, 10, 20]'); replaces the sampler's range of one it searches",
    )
    parser.set_defaults(command_parser=parser)


def _repair_storage(namespace: argparse.Namespace) -> int:
    from sb3_ertsq.experiment.sweep.journal import repair_journal
    from sb3_ertsq.experiment.sweep.storage import journal_path

    storage = namespace.storage
    if storage is not None and not storage.endswith(".log"):
        usage_error(namespace.command_parser, ExperimentError(
            f"--repair-storage repairs journal files (.log); {storage} is not one (a database keeps its own records)"
        ))  # fmt: skip
    try:
        report = repair_journal(journal_path(storage, Path(namespace.output_dir)))
    except ExperimentError as error:
        print(f"{namespace.command_parser.prog}: error: {cut(str(error))}", file=sys.stderr)
        return 1
    print(report.summary())
    return 0


def _run_sweep(namespace: argparse.Namespace) -> int:
    from sb3_ertsq.experiment.sweep import SweepSettings, run_sweep
    from sb3_ertsq.experiment.sweep.study import StudySettingsError

    if namespace.repair_storage:
        return _repair_storage(namespace)
    for flag in ("algo", "env"):
        if getattr(namespace, flag) is None:
            namespace.command_parser.error(f"the following arguments are required: --{flag}")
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
            seeds_per_trial=namespace.seeds_per_trial,
            sampler=namespace.sampler,
            pruner=namespace.pruner,
            n_startup_trials=namespace.n_startup_trials,
            seed=namespace.seed,
            output_dir=namespace.output_dir,
            fixed=parse_overrides(namespace.params),
            env_kwargs=parse_overrides(namespace.env_kwargs, "--env-kwargs") or None,
            search=parse_overrides(namespace.search),
            heartbeat_interval=namespace.heartbeat_interval,
            grace_period=namespace.grace_period,
            continue_study=namespace.continue_study,
        )
    except (CLIError, ExperimentError) as error:
        usage_error(namespace.command_parser, error)
    try:
        run_sweep(settings)
    except StudySettingsError as error:
        usage_error(namespace.command_parser, error)
    except ExperimentError as error:  # the study cannot go on (a torn journal): said, without a traceback
        print(f"{namespace.command_parser.prog}: error: {cut(str(error))}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    return 0


# A usage error is cut to this many characters: a value given on the command line or in a file can be megabytes long.
MAX_ERROR_CHARS = 2000


def cut(message: str, limit: int = MAX_ERROR_CHARS) -> str:
    """``message``, cut to ``limit`` characters, saying how many more there were."""
    return message if len(message) <= limit else f"{message[:limit]}... ({len(message) - limit} more characters)"


def usage_error(parser: argparse.ArgumentParser, error: Exception) -> NoReturn:
    """Exit with status 2 and the usage, as argparse does, saying (cut to :data:`MAX_ERROR_CHARS`) what was wrong."""
    parser.error(cut(str(error)))


# The exit status of a run stopped by Ctrl-C or SIGTERM (128 + SIGINT, as shells report it)
EXIT_INTERRUPTED = 130


def _run_train(parser: argparse.ArgumentParser, namespace: argparse.Namespace, command: str) -> int:
    values = {field.name: getattr(namespace, field.name) for field in dataclasses.fields(TrainArgs)}
    try:
        train(TrainArgs(**values), command=command)
    except ExperimentError as error:
        usage_error(parser, error)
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
    if namespace.command == "experiment":
        return _run_experiment(namespace)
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


__all__ = ["build_parser", "main", "train_main"]


if __name__ == "__main__":
    sys.exit(main())
