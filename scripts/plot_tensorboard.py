"""Plot TensorBoard curves of several runs side by side with matplotlib (the figure of docs/tensorboard.md).

Usage::

    for algo in qlearning erqlearning dynaq treedynaq ertsq; do
        sb3-ertsq train --algo $algo --env MountainCarEnv-v0 --tensorboard-log runs/demo --save-path models/demo_$algo
    done
    python scripts/plot_tensorboard.py --logdir runs/demo --out docs/img/tensorboard_curves.png

Each run folder under ``--logdir`` (one per ``learn()``; SB3 names them ``<tb_log_name>_<n>``) becomes one line, labelled
by the algorithm of its CleanRL-style name ``<env>__<algo>__<seed>__<time>``. A tag a run lacks is skipped for it; the
last panel shows the final ``tree/partition`` image of the ``--image-run`` run (ERTS-Q by default).
"""

from __future__ import annotations

import argparse
import io
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from PIL import Image
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from sb3_ertsq.experiment import PAPER_THRESHOLDS

DEFAULT_TAGS = ("rollout/ep_len_mean", "train/td_error", "planning/td_error", "tree/n_leaves", "time/fps")


def run_label(run: Path) -> tuple[str, str | None]:
    """(label, env id) of a run folder named ``<env>__<algo>__<seed>__<time>_<n>``; the folder name otherwise."""
    parts = re.sub(r"_\d+$", "", run.name).split("__")
    if len(parts) == 4:
        return parts[1], parts[0]
    return run.name, None


def load_runs(logdir: Path) -> list[tuple[str, str | None, EventAccumulator]]:
    """Every run folder under ``logdir`` with an event file, loaded with all its scalars and images."""
    runs = []
    for run in sorted({path.parent for path in logdir.rglob("events.out.tfevents.*")}):
        events = EventAccumulator(str(run), size_guidance={"scalars": 0, "images": 0})
        events.Reload()
        runs.append((*run_label(run), events))
    if not runs:
        raise SystemExit(f"no TensorBoard event files under {logdir}")
    return runs


def plot(
    runs: list[tuple[str, str | None, EventAccumulator]],
    tags: tuple[str, ...],
    image_tag: str | None,
    image_run: str | None = None,
) -> plt.Figure:
    """A grid with one panel per tag (a line per run) and the last ``image_tag`` image of ``image_run`` (else any run)."""
    images = [
        (label, events.Images(image_tag)[-1])
        for label, _, events in runs
        if image_tag and image_tag in events.Tags()["images"]
    ]
    n_panels = len(tags) + (1 if images else 0)
    columns = min(3, n_panels)
    rows = -(-n_panels // columns)
    figure, axes = plt.subplots(rows, columns, figsize=(5.2 * columns, 3.8 * rows), squeeze=False)
    labels = list(dict.fromkeys(label for label, _, _ in runs))
    colors = {label: f"C{index % 10}" for index, label in enumerate(labels)}
    for axis, tag in zip(axes.flat, tags, strict=False):
        for label, env_id, events in runs:
            if tag not in events.Tags()["scalars"]:
                continue
            points = events.Scalars(tag)
            axis.plot([p.step for p in points], [p.value for p in points], label=label, color=colors[label], lw=1.3)
            # the paper's episode-length threshold
            if tag == "rollout/ep_len_mean" and env_id in PAPER_THRESHOLDS:
                axis.axhline(PAPER_THRESHOLDS[env_id], color="grey", ls="--", lw=0.8)
        axis.set_title(tag, fontsize=10)
        axis.set_xlabel("timesteps")
        axis.grid(alpha=0.3)
        if tag in ("train/td_error", "planning/td_error"):
            axis.set_yscale("log")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    axes.flat[0].legend(handles, labels, fontsize=8)
    if images:
        label, event = next(((name, event) for name, event in images if name == image_run), images[-1])
        axis = axes.flat[len(tags)]
        axis.imshow(np.asarray(Image.open(io.BytesIO(event.encoded_image_string)).convert("RGB")))
        axis.set_title(f"{image_tag} ({label}, step {event.step})", fontsize=10)
        axis.axis("off")
    for axis in list(axes.flat)[n_panels:]:
        axis.axis("off")
    figure.tight_layout()
    return figure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logdir", type=Path, default=Path("runs"), help="the TensorBoard log folder")
    parser.add_argument("--out", type=Path, default=Path("docs/img/tensorboard_curves.png"), help="the PNG to write")
    parser.add_argument("--tags", nargs="+", default=list(DEFAULT_TAGS), help="the scalar tags to plot")
    parser.add_argument("--image-tag", default="tree/partition", help="the image tag shown in the last panel ('' for none)")
    parser.add_argument("--image-run", default="ertsq", help="the run (algorithm) whose image is shown, if it has one")
    args = parser.parse_args()
    figure = plot(load_runs(args.logdir), tuple(args.tags), args.image_tag or None, args.image_run)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
