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


def curves_title(counts: Sequence[int]) -> str:
    """What the lines of a figure whose curves have ``counts`` runs are: one run each has no band to speak of."""
    if max(counts) == 1:
        return "1 run per curve (no band)"
    if min(counts) == max(counts):
        return f"mean over {counts[0]} runs, 95% band"
    return "mean over runs, 95% band (none for a curve of 1 run)"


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
    counts: list[int] = []
    figure, axis = plt.subplots(figsize=(7, 4.5))
    for k, folder in enumerate(folders):
        runs = find_runs(Path(folder), x_axis, y_axis, window)
        label = labels[k] if labels else Path(folder).name
        x, mean, half = aggregate(runs, x_axis)
        curves[label] = (x, mean, half)
        axis.plot(x, mean, label=f"{label} ({len(runs)} run{'s' if len(runs) > 1 else ''})")
        if len(runs) > 1:
            axis.fill_between(x, mean - half, mean + half, alpha=0.25)
        counts.append(len(runs))
    axis.set_xlabel(x_axis)
    axis.set_ylabel(f"episode {y_axis}")
    axis.set_title(title or curves_title(counts))
    axis.legend()
    figure.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=100)
    plt.close(figure)
    return curves


@dataclass(frozen=True)
class EnvPicture:
    """What ``--tree`` knows of a built-in env: its actions' names, its state axes, and what to draw beneath."""

    actions: tuple[str, ...]
    axes: tuple[str, str]
    draw: Any  # (matplotlib axis) -> None


def _draw_maze(axis: Any) -> None:
    """The maze's blocks and pillar (dark), its goal (green) and its four start cells (blue)."""
    from matplotlib.patches import Circle, Rectangle

    from sb3_ertsq.envs.maze import MAZE_CIRCLES, MAZE_GOAL, MAZE_MOVE, MAZE_RECTANGLES, MAZE_STARTS

    for x0, y0, x1, y1 in MAZE_RECTANGLES:
        axis.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.15", zorder=3))
    for cx, cy, radius in MAZE_CIRCLES:
        axis.add_patch(Circle((cx, cy), radius, color="0.15", zorder=3))
    x0, y0, x1, y1 = MAZE_GOAL
    axis.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor="none", edgecolor="tab:green", linewidth=2.5, zorder=4))
    axis.text((x0 + x1) / 2, y1 + 3, "goal", color="tab:green", ha="center", va="bottom", fontweight="bold", zorder=4,
              bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"})  # fmt: skip
    for x, y in MAZE_STARTS:
        half = MAZE_MOVE
        axis.add_patch(Rectangle((x - half, y - half), 2 * half, 2 * half, color="tab:blue", zorder=4))


def _draw_mountain_car(axis: Any) -> None:
    """The goal's position (x = 0.5) and the line of zero velocity."""
    from sb3_ertsq.envs.mountain_car import MOUNTAIN_CAR_GOAL

    axis.axvline(MOUNTAIN_CAR_GOAL, color="tab:green", linewidth=2.5, zorder=4)
    axis.text(MOUNTAIN_CAR_GOAL, 0.0, "goal ", color="tab:green", ha="right", va="center", fontweight="bold", zorder=4,
              bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"})  # fmt: skip
    axis.axhline(0.0, color="0.3", linewidth=0.8, linestyle="--", zorder=4)


ENV_PICTURES = {
    "MazeEnv-v0": EnvPicture(("up", "down", "left", "right"), ("x", "y"), _draw_maze),
    "MountainCarEnv-v0": EnvPicture(("push left", "no push", "push right"), ("position", "velocity"), _draw_mountain_car),
}


@dataclass
class TreePlot:
    """What ``plot_tree`` drew: the greedy action per cell (bins_y, bins_x), the legend's entries, the env drawn in."""

    greedy: np.ndarray
    legend: list[str]
    env_id: str | None


def plot_tree(model: Any, out: str, env_id: str | None = None, title: str | None = None) -> TreePlot:
    """The greedy action of every cell of discrete(·) over a 2-D state space, a colour per action with a legend, the
    tree's leaves outlined on it and, for the built-in envs, the env drawn in (the maze's walls, goal and starts; the
    mountain car's goal and zero velocity, axes named). ``env_id``: the model's own by default."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch, Rectangle

    grid = model.grid
    if grid.n_dims != 2:
        raise ExperimentError(f"--tree draws 2-D state spaces; this model's has {grid.n_dims} dimensions")
    q = model.policy.q_table
    n_actions = q.shape[1]
    # the centre of every cell, row by row (y), and its greedy action
    centers = [grid.low[d] + (np.arange(grid.bins[d]) + 0.5) * (grid.high[d] - grid.low[d]) / grid.bins[d] for d in (0, 1)]
    cells = np.array([grid.cell(np.array([cx, cy])) for cy in centers[1] for cx in centers[0]])
    greedy = np.argmax(q[cells], axis=1).reshape(len(centers[1]), len(centers[0]))
    env_id = env_id or getattr(model, "env_id", None)
    picture = ENV_PICTURES.get(env_id or "")
    if picture is not None and len(picture.actions) != n_actions:
        picture = None
    names = picture.actions if picture is not None else tuple(f"action {a}" for a in range(n_actions))
    colours = [plt.get_cmap("tab10" if n_actions <= 10 else "tab20")(a % 20) for a in range(n_actions)]
    figure, axis = plt.subplots(figsize=(6.5, 7))
    extent = (grid.low[0], grid.high[0], grid.low[1], grid.high[1])
    # a cell whose actions all have one value (never updated, most often) prefers none: drawn blank, not as action 0
    tied = (q[cells].max(axis=1) == q[cells].min(axis=1)).reshape(greedy.shape)
    shown = np.ma.masked_where(tied, greedy)
    palette = ListedColormap(colours)
    axis.imshow(shown, origin="lower", extent=extent, aspect="auto", cmap=palette, vmin=-0.5, vmax=n_actions - 0.5,
                alpha=0.55, interpolation="nearest", zorder=1)  # fmt: skip
    if picture is not None:
        picture.draw(axis)
    tree = getattr(model, "tree_model", None)
    if tree is not None:
        for leaf in tree.leaf_ids():
            low, high = tree.leaf_box(leaf)
            lo = np.maximum(low[:2], grid.low[:2])
            hi = np.minimum(high[:2], grid.high[:2])
            axis.add_patch(Rectangle(lo, *(hi - lo), fill=False, edgecolor="0.35", linewidth=0.5, zorder=2))
    axis.set_xlim(extent[0], extent[1])
    axis.set_ylim(extent[2], extent[3])
    axis.set_xlabel(picture.axes[0] if picture is not None else "state[0]")
    axis.set_ylabel(picture.axes[1] if picture is not None else "state[1]")
    handles = [Patch(color=colours[a], alpha=0.55, label=names[a]) for a in range(n_actions)]
    if tied.any():
        handles.append(Patch(facecolor="white", edgecolor="0.6", label=f"no preference ({int(tied.sum())} cells)"))
    if tree is not None:
        handles.append(Patch(facecolor="none", edgecolor="0.35", label=f"tree leaf ({tree.n_leaves})"))
    axis.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=min(len(handles), 3),
                title="greedy action", frameon=False)  # fmt: skip
    leaves = f", {tree.n_leaves} leaves" if tree is not None else ""
    axis.set_title(title or f"{type(model).__name__}: greedy action per cell{leaves}")
    figure.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=100)
    plt.close(figure)
    return TreePlot(greedy, [str(handle.get_label()) for handle in handles], env_id if picture is not None else None)
