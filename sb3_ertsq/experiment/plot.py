"""``sb3-ertsq plot``: learning curves of run folders (rl-zoo3's ``plot_train`` / ``all_plots``), and a saved model's
tree partition with its greedy policy.

Curves: each folder given is one group (one line), every run under it one seed: SB3 Monitor CSVs (``*monitor.csv``,
one value per episode) or, where a folder has none, TensorBoard event files (``rollout/ep_len_mean`` or
``rollout/ep_rew_mean``, SB3's mean over the last 100 episodes, per timestep). The line is the mean over the runs, the
band its 95% normal interval (1.96 standard errors; none for one run), on a common x: the episodes all runs reached,
or a grid of timesteps inside every run's range (runs interpolated onto it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_ertsq.experiment.protocol import mean_curve_with_ci
from sb3_ertsq.experiment.registry import ExperimentError

X_AXES = ("timesteps", "episodes")
Y_AXES = ("length", "reward")
TB_TAGS = {"length": "rollout/ep_len_mean", "reward": "rollout/ep_rew_mean"}
GRID_POINTS = 200


@dataclass
class Run:
    """One seed's curve: x (timesteps or episodes) and y."""

    path: Path
    x: np.ndarray
    y: np.ndarray


def read_monitor(path: Path, x_axis: str, y_axis: str, window: int) -> Run:
    """A Monitor CSV's episodes (``r``, ``l``), y smoothed by a trailing mean over ``window`` episodes."""
    import csv

    with open(path) as handle:
        lines = [line for line in handle if not line.startswith("#")]
    rows = list(csv.DictReader(lines))
    if not rows:
        raise ExperimentError(f"{path}: no episode in this Monitor file")
    lengths = np.array([float(row["l"]) for row in rows])
    values = lengths if y_axis == "length" else np.array([float(row["r"]) for row in rows])
    if window > 1:
        cumulative = np.cumsum(np.insert(values, 0, 0.0))
        counts = np.minimum(np.arange(1, len(values) + 1), window)
        values = (cumulative[1:] - cumulative[np.arange(1, len(values) + 1) - counts]) / counts
    x = np.arange(1, len(values) + 1, dtype=np.float64) if x_axis == "episodes" else np.cumsum(lengths)
    return Run(path, x, values)


def read_events(folder: Path, y_axis: str) -> Run | None:
    """The TensorBoard scalar curve of one run folder (None when it lacks the tag)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    events.Reload()
    tag = TB_TAGS[y_axis]
    if tag not in events.Tags().get("scalars", []):
        return None
    scalars = events.Scalars(tag)
    return Run(folder, np.array([s.step for s in scalars], dtype=np.float64), np.array([s.value for s in scalars]))


def find_runs(folder: Path, x_axis: str, y_axis: str, window: int) -> list[Run]:
    """Every run under ``folder``: its Monitor CSVs, else its TensorBoard run folders."""
    if not folder.is_dir():
        raise ExperimentError(f"{folder} is not a folder")
    monitors = sorted(folder.rglob("*monitor.csv"))
    if monitors:
        return [read_monitor(path, x_axis, y_axis, window) for path in monitors]
    if x_axis == "episodes":
        raise ExperimentError(
            f"{folder} has no Monitor CSV, and TensorBoard curves are per timestep: use --x timesteps, or log with "
            "SB3's Monitor(env, filename) for per-episode curves"
        )
    run_folders = sorted({path.parent for path in folder.rglob("events.out.tfevents.*")})
    runs = [run for run in (read_events(path, y_axis) for path in run_folders) if run is not None and len(run.x)]
    if not runs:
        raise ExperimentError(f"{folder}: no Monitor CSV and no TensorBoard run with {TB_TAGS[y_axis]}")
    return runs


def aggregate(runs: Sequence[Run], x_axis: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, mean, 95% half-width) over ``runs`` on their common x."""
    if x_axis == "episodes":
        n = min(len(run.y) for run in runs)
        x = np.arange(1, n + 1, dtype=np.float64)
        ys = np.stack([run.y[:n] for run in runs])
    else:
        low, high = max(run.x[0] for run in runs), min(run.x[-1] for run in runs)
        if high < low:
            raise ExperimentError("the runs' timesteps do not overlap; plot them in separate groups")
        x = np.linspace(low, high, GRID_POINTS) if high > low else np.array([low])
        ys = np.stack([np.interp(x, run.x, run.y) for run in runs])
    mean, half = mean_curve_with_ci(ys)
    return x, mean, half


def plot_curves(
    folders: Sequence[str],
    out: str,
    x_axis: str = "timesteps",
    y_axis: str = "length",
    window: int = 10,
    labels: Sequence[str] | None = None,
    title: str | None = None,
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Write the groups' curves to ``out`` (PNG); returns {label: (x, mean, half-width)}."""
    if x_axis not in X_AXES or y_axis not in Y_AXES:
        raise ExperimentError(f"--x is one of {X_AXES} and --y one of {Y_AXES}, got {x_axis!r}, {y_axis!r}")
    if labels is not None and len(labels) != len(folders):
        raise ExperimentError(f"--labels gives {len(labels)} names for {len(folders)} folders")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    figure, axis = plt.subplots(figsize=(7, 4.5))
    for k, folder in enumerate(folders):
        runs = find_runs(Path(folder), x_axis, y_axis, window)
        label = labels[k] if labels else Path(folder).name
        x, mean, half = aggregate(runs, x_axis)
        curves[label] = (x, mean, half)
        axis.plot(x, mean, label=f"{label} ({len(runs)} run{'s' if len(runs) > 1 else ''})")
        axis.fill_between(x, mean - half, mean + half, alpha=0.25)
    axis.set_xlabel(x_axis)
    axis.set_ylabel(f"episode {y_axis}")
    axis.set_title(title or "mean over runs, 95% band")
    axis.legend()
    figure.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=100)
    plt.close(figure)
    return curves


# Arrows (dx, dy) of the built-in envs' actions: the maze moves up/down/left/right, the car pushes left/none/right.
ACTION_ARROWS = {
    "MazeEnv-v0": [(0.0, 1.0), (0.0, -1.0), (-1.0, 0.0), (1.0, 0.0)],
    "MountainCarEnv-v0": [(-1.0, 0.0), (0.0, 0.0), (1.0, 0.0)],
}


def plot_tree(model: Any, out: str, env_id: str | None = None, title: str | None = None) -> np.ndarray:
    """The tree's leaves over a 2-D state space with the greedy action of every cell of discrete(·) (an arrow where
    the env's actions have directions, else the action's colour); returns the greedy action per cell (bins_y, bins_x)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    grid = model.grid
    if grid.n_dims != 2:
        raise ExperimentError(f"--tree draws 2-D state spaces; this model's has {grid.n_dims} dimensions")
    q = model.policy.q_table
    # the centre of every cell, row by row (y), and its greedy action
    centers = [grid.low[d] + (np.arange(grid.bins[d]) + 0.5) * (grid.high[d] - grid.low[d]) / grid.bins[d] for d in (0, 1)]
    cells = np.array([grid.cell(np.array([cx, cy])) for cy in centers[1] for cx in centers[0]])
    greedy = np.argmax(q[cells], axis=1).reshape(len(centers[1]), len(centers[0]))
    figure, axis = plt.subplots(figsize=(6, 6))
    extent = (grid.low[0], grid.high[0], grid.low[1], grid.high[1])
    arrows = ACTION_ARROWS.get(env_id or "")
    if arrows is None or len(arrows) != q.shape[1]:
        image = axis.imshow(greedy, origin="lower", extent=extent, aspect="auto", cmap="tab10", alpha=0.5)
        figure.colorbar(image, ax=axis, label="greedy action")
    else:
        xs, ys = np.meshgrid(centers[0], centers[1])
        u = np.array([arrows[a][0] for a in greedy.ravel()]).reshape(greedy.shape)
        v = np.array([arrows[a][1] for a in greedy.ravel()]).reshape(greedy.shape)
        axis.quiver(xs, ys, u, v, angles="xy", pivot="mid", color="tab:blue", width=0.003)
    tree = getattr(model, "tree_model", None)
    if tree is not None:
        for leaf in tree.leaf_ids():
            low, high = tree.leaf_box(leaf)
            lo = np.maximum(low[:2], grid.low[:2])
            hi = np.minimum(high[:2], grid.high[:2])
            axis.add_patch(Rectangle(lo, *(hi - lo), fill=False, edgecolor="0.35", linewidth=0.6))
    axis.set_xlim(extent[0], extent[1])
    axis.set_ylim(extent[2], extent[3])
    axis.set_xlabel("state[0]")
    axis.set_ylabel("state[1]")
    leaves = f", {tree.n_leaves} leaves" if tree is not None else ""
    axis.set_title(title or f"{type(model).__name__}: greedy action per cell{leaves}")
    figure.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=100)
    plt.close(figure)
    return greedy
