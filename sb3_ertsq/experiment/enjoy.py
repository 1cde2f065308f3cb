"""``sb3-ertsq enjoy``: watch a trained agent (rl-zoo3's ``enjoy``), and record it as a GIF.

The model is found from ``-f`` (a ``.zip``, a save path without it, or a folder holding one), loaded with its
algorithm's ``load``, and run for ``--n-timesteps`` steps in a fresh ``gym.make(env)``; each finished episode's return
and length are printed. Actions are greedy unless ``--stochastic`` (ε-greedy), as rl-zoo3 does for off-policy
algorithms. The env renders ``"human"`` where it can and a display exists, else ``"rgb_array"``; ``--record
out.gif`` writes the frames as an animated GIF (Pillow, which matplotlib already needs). On the maze the frames also
draw the path walked so far and, with ``--show-tree``, the leaves of the model's tree underneath.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_ertsq.experiment.registry import ExperimentError, load_model
from sb3_ertsq.representation.discrete_spaces import is_discrete_space
from sb3_ertsq.representation.discretize import pair_space

MAZE = "MazeEnv-v0"
TRAIL_COLOR = (230, 120, 20)
LEAF_COLOR = (110, 110, 110)


@dataclass
class EnjoySettings:
    """One ``enjoy`` run (rl-zoo3's flag names where it has them)."""

    algo: str
    env: str
    folder: str
    n_timesteps: int = 1000
    deterministic: bool = True
    render: bool = True
    seed: int = 0
    record: str | None = None
    show_tree: bool = False
    frame_skip: int = 1  # keep every k-th frame in the recording
    allow_other_env: bool = False  # run on ``env`` though the model learned on another (same spaces)


@dataclass
class Episode:
    """One finished episode."""

    reward: float
    length: int


def find_model(folder: str, env_id: str) -> Path:
    """The model file ``-f`` names: itself (``.zip``), ``<f>.zip``, or in a folder ``<env>.zip``, ``best_model.zip``
    or its only ``.zip`` (checkpoints aside)."""
    path = Path(folder)
    if path.suffix == ".zip" and path.is_file():
        return path
    if path.with_name(path.name + ".zip").is_file():
        return path.with_name(path.name + ".zip")
    if path.is_dir():
        for name in (f"{env_id}.zip", "best_model.zip"):
            if (path / name).is_file():
                return path / name
        found = sorted(p for p in path.glob("*.zip") if not p.name.endswith(".checkpoint.zip"))
        if len(found) == 1:
            return found[0]
        if found:
            raise ExperimentError(f"{folder} holds several models ({', '.join(p.name for p in found)}); pass one with -f")
    raise ExperimentError(f"no model at {folder}: expected a .zip, <path>.zip, or a folder holding one")


def check_model_env(model: Any, env_id: str, env: gym.Env, allow_other_env: bool = False) -> None:
    """Refuse to run ``model`` on ``env`` (made from ``env_id``) when it learned on another env (unless
    ``allow_other_env``) or when the env's spaces are not the model's (a model cannot act on those)."""
    if model.env_id is not None and model.env_id != env_id and not allow_other_env:
        raise ExperimentError(
            f"the model learned on {model.env_id}, not on {env_id}: pass --env {model.env_id}, or --allow-other-env "
            f"to run it on {env_id} anyway"
        )
    space = env.observation_space
    same = env.action_space == model.action_space and (
        space == model.observation_space
        or (
            (isinstance(space, gym.spaces.Box) or is_discrete_space(space))
            and pair_space(space, model.grid) == model.discretized_observation_space
        )
    )
    if not same:
        raise ExperimentError(
            f"{env_id}'s spaces ({space}, {env.action_space}) are not the model's ({model.observation_space}, "
            f"{model.action_space}{', learned on ' + model.env_id if model.env_id else ''})"
        )


def render_mode_for(env_id: str, render: bool, record: bool) -> str | None:
    """``"human"`` where the env has it and a display exists (and nothing is recorded), else ``"rgb_array"`` when
    frames are needed or the env has no human mode, else None."""
    if not (render or record):
        return None
    modes = _render_modes(env_id)
    display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if render and not record and display and "human" in modes:
        return "human"
    return "rgb_array" if "rgb_array" in modes else None


def _has_human_mode(env_id: str) -> bool:
    return "human" in _render_modes(env_id)


def _render_modes(env_id: str) -> list[str]:
    env = gym.make(env_id)
    try:
        return list(env.metadata.get("render_modes", []))
    finally:
        env.close()


def overlay(frame: np.ndarray, trail: list[np.ndarray], leaves: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The maze frame with the leaves' boxes (outlines) under the path walked so far (dots)."""
    from sb3_ertsq.envs.maze import MAZE_MOVE, RENDER_SCALE, pixel
    from sb3_ertsq.envs.rendering import fill_disc, fill_rect

    image = frame.copy()
    for low, high in leaves:
        top, left = pixel(float(low[0]), float(high[1]))
        bottom, right = pixel(float(high[0]), float(low[1]))
        for r0, c0, r1, c1 in ((top, left, top + 1, right), (bottom - 1, left, bottom, right)):
            fill_rect(image, r0, c0, r1, c1, LEAF_COLOR)
        for r0, c0, r1, c1 in ((top, left, bottom, left + 1), (top, right - 1, bottom, right)):
            fill_rect(image, r0, c0, r1, c1, LEAF_COLOR)
    for point in trail:
        fill_disc(image, *pixel(float(point[0]), float(point[1])), MAZE_MOVE / 4 * RENDER_SCALE, TRAIL_COLOR)
    return image


def _colour_codes(frame: np.ndarray) -> np.ndarray:
    rgb = np.asarray(frame, dtype=np.uint32)
    return (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]


def palette_images(frames: list[np.ndarray]) -> list[Any] | None:
    """The frames as palette images of their own colours, exactly, when all of them together use at most 256
    (the built-in envs' drawings do); None otherwise. Pillow's per-frame quantizing takes far longer."""
    from PIL import Image

    if any(np.ndim(frame) != 3 or np.shape(frame)[-1] != 3 for frame in frames):
        return None
    seen = np.zeros(1 << 24, dtype=bool)  # one flag per RGB colour: 16 MB, and no sorting of every pixel
    for frame in frames:
        seen[_colour_codes(frame)] = True
    colours = np.flatnonzero(seen)
    if colours.size > 256:
        return None
    index_of = np.zeros(1 << 24, dtype=np.uint8)
    index_of[colours] = np.arange(colours.size, dtype=np.uint8)
    palette = np.stack([colours >> 16, (colours >> 8) & 255, colours & 255], axis=1).astype(np.uint8).ravel().tolist()
    images = []
    for frame in frames:
        image = Image.fromarray(index_of[_colour_codes(frame)])  # mode "L": putpalette makes it "P"
        image.putpalette(palette)
        images.append(image)
    return images


def write_gif(frames: list[np.ndarray], path: Path, fps: int) -> None:
    """``frames`` (RGB uint8) as an animated GIF that loops."""
    from PIL import Image

    if not frames:
        raise ExperimentError("nothing to record: the env rendered no frames")
    images = palette_images(frames)
    if images is None:
        images = [Image.fromarray(np.ascontiguousarray(frame)) for frame in frames]  # Pillow quantizes each frame
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=max(1, round(1000 / fps)), loop=0)


def enjoy(settings: EnjoySettings, log: Any = print) -> list[Episode]:
    """Run the model of ``settings`` and return its finished episodes (printing each); record frames if asked."""
    if settings.record is not None and Path(settings.record).suffix.lower() != ".gif":
        raise ExperimentError(f"--record writes a GIF: give a path ending in .gif, got {settings.record!r}")
    if settings.n_timesteps < 1 or settings.frame_skip < 1:
        raise ExperimentError("--n-timesteps and --frame-skip must be >= 1")
    path = find_model(settings.folder, settings.env)
    model = load_model(settings.algo, path)
    mode = render_mode_for(settings.env, settings.render, settings.record is not None)
    env = gym.make(settings.env, render_mode=mode)
    try:
        check_model_env(model, settings.env, env, settings.allow_other_env)
    except ExperimentError:
        env.close()
        raise
    if settings.render and mode != "human" and settings.record is None:
        log(
            f"{settings.env}: nothing is drawn ({'no display' if _has_human_mode(settings.env) else 'it has no window'}"
            "); pass --record out.gif to see the episodes, or --no-render to silence this"
        )
    leaves: list[tuple[np.ndarray, np.ndarray]] = []
    if settings.show_tree and settings.env == MAZE and hasattr(model, "tree_model"):
        tree = model.tree_model
        leaves = [tree.leaf_box(leaf) for leaf in tree.leaf_ids()]
    frames: list[np.ndarray] = []
    trail: list[np.ndarray] = []
    episodes: list[Episode] = []
    log(f"{type(model).__name__} from {path}, {'greedy' if settings.deterministic else 'ε-greedy'} actions")
    try:
        obs, _ = env.reset(seed=settings.seed)
        reward_sum, length = 0.0, 0
        for step in range(settings.n_timesteps):
            if settings.record is not None and step % settings.frame_skip == 0:
                frame = env.render()
                if isinstance(frame, np.ndarray):  # rgb_array
                    frames.append(overlay(frame, trail, leaves) if settings.env == MAZE else frame)
            action, _ = model.predict(obs, deterministic=settings.deterministic)
            obs, reward, terminated, truncated, _ = env.step(int(action))
            if settings.env == MAZE:
                trail.append(np.asarray(obs, dtype=np.float64).copy())
            reward_sum += float(reward)
            length += 1
            if terminated or truncated:
                episodes.append(Episode(reward_sum, length))
                log(f"episode {len(episodes)}: return {reward_sum:.6g}, length {length}")
                obs, _ = env.reset()
                reward_sum, length, trail = 0.0, 0, []
    finally:
        env.close()
    if not episodes:
        log(
            f"no episode ended within {settings.n_timesteps} steps "
            f"(the one under way: {length} steps, return {reward_sum:.6g})"
        )
    if settings.record is not None:
        fps = int(env.metadata.get("render_fps", 30) or 30)
        write_gif(frames, Path(settings.record), fps)
        log(f"recorded {len(frames)} frames to {settings.record}")
    return episodes
