"""Render the pictures of the built-in environments for docs/environments.md.

Writes ``maze.png`` (the maze layout with a shortest path from each start corner to the goal) and
``mountain_car.png`` (the valley at the start state), both from the envs' own numpy renderers.

    python scripts/render_envs.py            # writes docs/img/maze.png and docs/img/mountain_car.png
    python scripts/render_envs.py --out-dir /tmp/pictures
"""

from __future__ import annotations

import argparse
from collections import deque
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sb3_ertsq.envs.maze import MAZE_GOAL, MAZE_SIZE, MAZE_STARTS, RENDER_SCALE, RENDER_WALL, MazeEnv, render_maze
from sb3_ertsq.envs.mountain_car import render_mountain_car

CORNER_NAMES = ["0: (2.5, 2.5)", "1: (297.5, 2.5)", "2: (2.5, 297.5)", "3: (297.5, 297.5)"]
PATH_COLORS = ["tab:red", "tab:orange", "tab:purple", "tab:blue"]


def shortest_path(corner: int) -> list[tuple[float, float]]:
    """Positions along a shortest path from ``corner`` into the goal, by breadth-first search over the env's moves."""
    env = MazeEnv()
    start = tuple(env.reset(options={"corner": corner})[0].tolist())
    parent: dict[tuple[float, float], tuple[float, float] | None] = {start: None}
    queue = deque([start])
    while queue:
        here = queue.popleft()
        for action in range(4):
            env.state = np.array(here)
            obs, _, terminated, _, _ = env.step(action)
            there = tuple(obs.tolist())
            if there in parent:
                continue
            parent[there] = here
            if terminated:
                path = [there]
                while parent[path[-1]] is not None:
                    path.append(parent[path[-1]])  # type: ignore[arg-type]
                return path[::-1]
            queue.append(there)
    raise RuntimeError(f"the goal is unreachable from corner {corner}")


def render_maze_figure(path: Path) -> None:
    # The renderer's pixels, shown in maze units (its walls lie outside [0, 300]).
    margin = RENDER_WALL / RENDER_SCALE
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    ax.imshow(render_maze(None), extent=(-margin, MAZE_SIZE + margin, -margin, MAZE_SIZE + margin))
    for corner in range(len(MAZE_STARTS)):
        xs, ys = zip(*shortest_path(corner), strict=True)
        ax.plot(xs, ys, color=PATH_COLORS[corner], linewidth=1.5, label=f"start {CORNER_NAMES[corner]}: {len(xs) - 1} moves")
    gx0, gy0, gx1, gy1 = MAZE_GOAL
    ax.text((gx0 + gx1) / 2, (gy0 + gy1) / 2, "goal", ha="center", va="center", fontsize=8, color="white")
    ax.set_xticks(range(0, 301, 50))
    ax.set_yticks(range(0, 301, 50))
    ax.set_title("MazeEnv-v0, with a shortest path from each start corner")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=2, fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out-dir",
        type=Path,
        default=Path(__file__).resolve().parents[1] / "docs" / "img",
        help="folder for maze.png and mountain_car.png",
    )
    args = parser.parse_args()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    render_maze_figure(args.out_dir / "maze.png")
    plt.imsave(args.out_dir / "mountain_car.png", render_mountain_car(-0.5))
    print(f"wrote {args.out_dir / 'maze.png'} and {args.out_dir / 'mountain_car.png'}")


if __name__ == "__main__":
    main()
