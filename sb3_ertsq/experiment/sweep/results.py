"""What a sweep leaves in its output folder: every trial as CSV, the best trial as a YAML entry of
``sb3_ertsq/hyperparams/<algo>.yml``'s layout, and Optuna's plots.
"""

from __future__ import annotations

import csv
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sb3_ertsq.experiment.sweep.samplers import constructor_arguments
from sb3_ertsq.experiment.sweep.settings import SweepSettings


def write_results(study: Any, settings: SweepSettings) -> None:
    """``trials.csv`` (every trial: number, state, value, seed, params, fail reason) and, once a trial completed,
    ``<algo>.yml``: the best trial as an rl-zoo3-style entry that ``sb3-ertsq train --hyperparams`` takes."""
    from optuna.trial import TrialState

    output = Path(settings.output_dir)
    trials = study.get_trials(deepcopy=False)
    names = sorted({name for trial in trials for name in trial.params})
    with open(output / "trials.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["number", "state", "value", "seed", *names, "fail_reason"])
        for trial in trials:
            writer.writerow(
                [trial.number, trial.state.name, trial.value, trial.user_attrs.get("seed")]
                + [trial.params.get(name) for name in names]
                + [trial.user_attrs.get("fail_reason", "")]
            )
    completed = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not completed:
        return
    if len(completed) >= 2:
        write_plots(study, output)
    best = study.best_trial
    # rl-zoo3's layout: the policy first (python -m sb3_ertsq.zoo reads the file as it is)
    arguments = constructor_arguments(settings.fixed, best.params)
    entry = {"policy": "TabularPolicy", **arguments, "n_timesteps": settings.n_timesteps}
    if settings.env_kwargs:
        entry["env_kwargs"] = settings.env_kwargs  # sb3-ertsq train and rl-zoo3 make the env with them
    metric = "minus the mean episode length" if settings.paper_metric else "the mean greedy return"
    header = (
        f"# Best of study {settings.name}: trial {best.number}, value {best.value:.6g}, "
        + (f"seeds {best.user_attrs['seeds']}" if best.user_attrs.get("seeds") else f"seed {best.user_attrs.get('seed')}")
        + "\n"
        f"# (sb3-ertsq sweep; objective: {metric})\n"
    )
    (output / f"{settings.algo}.yml").write_text(header + dump_entry(settings.env, entry))


def write_plots(study: Any, output: Path) -> None:
    """``history.png`` (the value of every trial and the best so far) and ``importance.png`` (PED-ANOVA, named
    explicitly: Optuna 4 defaults to fANOVA, which needs scikit-learn, and Optuna 5 to PED-ANOVA, so naming it makes
    every supported version compute the same importances)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.visualization import matplotlib as optuna_plots

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna_plots.plot_optimization_history(study)
        plt.savefig(output / "history.png", dpi=100, bbox_inches="tight")
        plt.close("all")
        # with few trials PED-ANOVA says its quantiles coincide (equal importances): the plot says as much
        warnings.simplefilter("ignore", UserWarning)
        try:
            optuna_plots.plot_param_importances(study, evaluator=optuna.importance.PedAnovaImportanceEvaluator())
        except (ValueError, RuntimeError):
            plt.close("all")
            return  # too few distinct trials for importances
        plt.savefig(output / "importance.png", dpi=100, bbox_inches="tight")
        plt.close("all")


class _EntryDumper(yaml.SafeDumper):
    """rl-zoo3's layout: block mappings, lists on one line (``bounds: [[-2.4, ...], [2.4, ...]]``)."""


_EntryDumper.add_representer(
    list, lambda dumper, data: dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True)
)


def dump_entry(env_id: str, entry: dict[str, Any]) -> str:
    """``entry`` as the YAML entry of ``env_id`` in an rl-zoo3-style hyperparameter file."""
    return yaml.dump({env_id: _plain(entry)}, Dumper=_EntryDumper, sort_keys=False, default_flow_style=False)


def _plain(value: Any) -> Any:
    """Tuples and numpy scalars as YAML's plain lists and numbers."""
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
