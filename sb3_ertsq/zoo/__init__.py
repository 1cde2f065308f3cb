"""The package's algorithms inside rl-baselines3-zoo (rl-zoo3): ``python -m sb3_ertsq.zoo train|enjoy|plot_train|all_plots``.

rl-zoo3's scripts look algorithms up in ``rl_zoo3.ALGOS`` and, for ``-optimize``, their search spaces in
``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` (and ``HYPERPARAMS_CONVERTER`` to load a trial back with
``--trial-id``). :func:`register` adds the six algorithms there under their ``--algo`` keys
(:data:`sb3_ertsq.experiment.registry.ALGORITHMS`), each with its own sampler of :mod:`sb3_ertsq.experiment.sweep`;
importing this module registers them, as importing :mod:`sb3_ertsq` registers the envs. :func:`main` then hands the
command line to rl-zoo3's own script, after two things rl-zoo3 cannot know:

- without ``--conf-file``, ``train`` reads the package's ``<algo>.yml``
  (:func:`~sb3_ertsq.experiment.hyperparams.default_hyperparams_file`), not rl-zoo3's own folder, which has none;
- a YAML file without an entry for ``--env`` (nor a ``default`` one) is refused before rl-zoo3 starts, naming the
  envs the file has; so is an entry with a key the algorithm does not take, naming the keys it does.

docs/zoo.md says how to use it and what differs from rl-zoo3's own algorithms.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sb3_ertsq.experiment.hyperparams import allowed_hyperparameters, default_hyperparams_file, read_hyperparams_file
from sb3_ertsq.experiment.registry import ALGORITHMS, ExperimentError
from sb3_ertsq.experiment.sweep import SAMPLE_PARAMS

# rl-zoo3's scripts that main() hands over to (rl_zoo3/cli.py's names)
SCRIPTS = ("train", "enjoy", "plot_train", "all_plots")
# Keys of an rl-zoo3 entry besides the constructor's kwargs: rl-zoo3 takes them out before the rest goes to the
# constructor (exp_manager.py), except policy, which it passes on (and deletes for -i).
ZOO_KEYS = (
    "policy",
    "n_timesteps",
    "n_envs",
    "env_kwargs",
    "normalize",
    "frame_stack",
    "monitor_kwargs",
    "env_wrapper",
    "vec_env_wrapper",
    "callback",
)
USAGE = f"""usage: python -m sb3_ertsq.zoo {{{",".join(SCRIPTS)}}} [rl-zoo3's arguments of that script]

Runs rl-zoo3's script with the algorithms of sb3_ertsq registered: --algo {" | ".join(ALGORITHMS)}.
Without --conf-file, `train` reads sb3_ertsq's own <algo>.yml. See docs/zoo.md.
"""


class ZooSampler:
    """``sample_<algo>_params(trial)`` of :mod:`sb3_ertsq.experiment.sweep` with rl-zoo3's sampler signature
    ``(trial, n_actions, n_envs, additional_args)``; our tables need none of the three."""

    def __init__(self, algo: str) -> None:
        self.algo = algo
        self.sample = SAMPLE_PARAMS[algo]

    def __call__(self, trial: Any, n_actions: int = 0, n_envs: int = 1, additional_args: Any = None) -> dict[str, Any]:
        return self.sample(trial)

    def __repr__(self) -> str:
        return f"ZooSampler({self.algo!r})"


def convert_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """A trial's parameters as constructor kwargs (``--trial-id``): our samplers name them as the constructors do."""
    return dict(sampled_params)


def register() -> None:
    """Add the algorithms, their samplers and the identity converter to rl-zoo3's public dicts (idempotent)."""
    import rl_zoo3
    from rl_zoo3 import hyperparams_opt

    for algo, cls in ALGORITHMS.items():
        rl_zoo3.ALGOS[algo] = cls
        hyperparams_opt.HYPERPARAMS_SAMPLER[algo] = ZooSampler(algo)
        hyperparams_opt.HYPERPARAMS_CONVERTER[algo] = convert_params


# ---------------------------------------------------------------------------------------------- conf files
def _train_options(argv: Sequence[str]) -> argparse.Namespace:
    """The few of rl-zoo3's ``train`` flags that decide which conf file and entry it reads (the rest is ignored)."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("-conf", "--conf-file", default=None)
    parser.add_argument("-i", "--trained-agent", default="")
    options, _ = parser.parse_known_args(list(argv))
    return options


def check_entry(path: Path, algo: str, env_id: str, continue_training: bool = False) -> None:
    """Refuse, naming what is wrong, a YAML conf file that rl-zoo3 would fail on with ``algo`` on ``env_id``.

    The file must map env ids to entries and hold ``env_id`` or ``default`` (what rl-zoo3 looks for); the entry may hold
    the constructor's kwargs and rl-zoo3's own keys (``ZOO_KEYS``); ``-i`` (continue training) needs ``policy``,
    which rl-zoo3 deletes before loading.
    """
    content = read_hyperparams_file(path)
    key = env_id if env_id in content else "default" if "default" in content else None
    if key is None:
        known = ", ".join(map(str, content)) or "none"
        raise ExperimentError(
            f"{path} has no hyperparameters for {env_id} (it has: {known}); add an entry {env_id}: to it, or pass "
            f"--conf-file with a YAML file that has one"
        )
    entry = content[key] or {}
    if not isinstance(entry, dict):
        raise ExperimentError(f"{path}: the entry of {key} must be a mapping, got {entry!r}")
    cls = ALGORITHMS[algo]
    allowed = [*dict.fromkeys([*allowed_hyperparameters(cls), *ZOO_KEYS])]
    unknown = [name for name in entry if name not in allowed]
    if unknown:
        raise ExperimentError(
            f"{path}: the entry of {key} has {', '.join(map(repr, unknown))}, which {cls.__name__} does not take; "
            f"allowed: {', '.join(allowed)}"
        )
    if continue_training and "policy" not in entry:
        raise ExperimentError(f"{path}: -i (continue training) needs policy: TabularPolicy in the entry of {key}")


def train_argv(argv: Sequence[str]) -> list[str]:
    """``argv`` of ``train`` with our conf file added when the algorithm is ours and none is given, once checked."""
    argv = list(argv)
    options = _train_options(argv)
    if options.algo not in ALGORITHMS:
        return argv  # rl-zoo3's own algorithms: its own conf files and checks
    if options.conf_file is None:
        found = default_hyperparams_file(options.algo)
        if found is None:
            raise ExperimentError(f"no {options.algo}.yml found (sb3_ertsq.experiment.hyperparams); pass --conf-file")
        argv += ["--conf-file", str(found)]
        path: Path | None = found
    else:
        path = Path(options.conf_file) if options.conf_file.endswith((".yml", ".yaml")) else None
    if path is not None:
        check_entry(path, options.algo, options.env, continue_training=options.trained_agent != "")
    return argv


# ---------------------------------------------------------------------------------------------- the command
def _script(name: str) -> Callable[[], None]:
    if name == "train":
        from rl_zoo3.train import train

        return train
    if name == "enjoy":
        from rl_zoo3.enjoy import enjoy

        return enjoy
    # the plots need rl-zoo3's "plots" extra (seaborn; scipy for all_plots)
    from rl_zoo3 import plots

    return plots.plot_train if name == "plot_train" else plots.all_plots


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m sb3_ertsq.zoo <script> [args]``: rl-zoo3's ``<script>`` with our algorithms registered."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(USAGE, end="")
        return
    name, rest = args[0], args[1:]
    if name not in SCRIPTS:
        print(USAGE, end="", file=sys.stderr)
        raise SystemExit(f"error: unknown script {name!r}; choose one of {', '.join(SCRIPTS)}")
    try:
        import rl_zoo3  # noqa: F401
    except ImportError as error:
        raise SystemExit(f'error: rl-zoo3 is not installed ({error}); pip install "sb3-ertsq[zoo]"') from error
    register()
    try:
        rest = train_argv(rest) if name == "train" else rest
    except ExperimentError as error:
        raise SystemExit(f"error: {error}") from error
    script = _script(name)
    # rl-zoo3's scripts parse sys.argv themselves
    saved = sys.argv
    sys.argv = [f"python -m sb3_ertsq.zoo {name}", *rest]
    try:
        script()
    finally:
        sys.argv = saved


# rl-zoo3 missing: main() says how to install it
with contextlib.suppress(ImportError):
    register()

__all__ = ["SCRIPTS", "ZooSampler", "check_entry", "main", "register", "train_argv"]
