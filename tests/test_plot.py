"""``sb3-ertsq plot``: curves from real Monitor CSVs and real TensorBoard event files, mean and band over seeds, and
a saved model's tree with its greedy policy."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_ertsq import ERTSQ, QLearning
from sb3_ertsq.cli import main
from sb3_ertsq.experiment.plot import aggregate, curves_title, find_runs, plot_curves, plot_tree, read_monitor

PNG = b"\x89PNG\r\n\x1a\n"


def monitored_runs(folder: Path, seeds: list[int]) -> list[Path]:
    """QLearning on MountainCar-v0 through SB3's Monitor with a file, one per seed."""
    paths = []
    for seed in seeds:
        path = folder / f"seed{seed}"
        env = DummyVecEnv([lambda seed=seed, path=path: Monitor(gym.make("MountainCar-v0"), str(path))])
        QLearning(env, seed=seed, bins=8).learn(3_000)
        env.close()
        paths.append(path.with_name(path.name + ".monitor.csv"))
    return paths


def test_monitor_curves_average_the_seeds(tmp_path: Path) -> None:
    files = monitored_runs(tmp_path / "qlearning", [0, 1, 2])
    runs = find_runs(tmp_path / "qlearning", "episodes", "length", window=1)
    assert [run.path for run in runs] == sorted(files)
    assert all(np.all(run.y == 200) for run in runs)  # MountainCar's time limit, 15 episodes each
    x, mean, half = aggregate(runs, "episodes")
    assert len(x) == 15 and np.all(mean == 200) and np.all(half == 0)
    smoothed = read_monitor(files[0], "timesteps", "reward", window=4)
    assert smoothed.x[-1] == 3_000 and np.all(smoothed.y == -200.0)


def test_the_band_is_the_95_percent_interval_of_the_runs(tmp_path: Path) -> None:
    folder = tmp_path / "g"
    folder.mkdir()
    for k, lengths in enumerate(([10, 20, 30], [30, 40, 50], [20, 30, 40, 60])):
        rows = "\n".join(f"{-n},{n},{i}" for i, n in enumerate(lengths))
        (folder / f"{k}.monitor.csv").write_text('#{"t_start": 0}\nr,l,t\n' + rows + "\n")
    x, mean, half = aggregate(find_runs(folder, "episodes", "length", window=1), "episodes")
    assert x.tolist() == [1, 2, 3] and mean.tolist() == [20, 30, 40]
    assert half == pytest.approx(1.96 * np.array([10, 10, 10]) / np.sqrt(3))
    # per timestep: interpolated onto the range every run covers
    x, mean, _ = aggregate(find_runs(folder, "timesteps", "length", window=1), "timesteps")
    assert x[0] == 30 and x[-1] == 60


def test_tensorboard_curves_and_the_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for seed in (0, 1):
        ERTSQ("MazeEnv-v0", seed=seed, tensorboard_log=str(tmp_path / "ertsq")).learn(20_000, log_interval=1)
    monitored_runs(tmp_path / "qlearning", [0])
    out = tmp_path / "curves.png"
    assert main(["plot", "-f", str(tmp_path / "ertsq"), "--out", str(out), "--y", "reward"]) == 0
    assert out.read_bytes()[:8] == PNG and "ertsq: 200 points" in capsys.readouterr().out
    curves = plot_curves([str(tmp_path / "ertsq"), str(tmp_path / "qlearning")], str(out), labels=["a", "b"])
    assert set(curves) == {"a", "b"} and curves["a"][0][-1] <= 20_000
    with pytest.raises(SystemExit):  # TensorBoard curves have no per-episode x
        main(["plot", "-f", str(tmp_path / "ertsq"), "--x", "episodes", "--out", str(out)])
    with pytest.raises(SystemExit):
        main(["plot", "--out", str(out)])


def test_one_run_is_not_called_a_mean_with_a_band() -> None:
    assert curves_title([1]) == curves_title([1, 1]) == "1 run per curve (no band)"
    assert curves_title([3, 3]) == "mean over 3 runs, 95% band"
    assert curves_title([1, 4]) == "mean over runs, 95% band (none for a curve of 1 run)"


def _pixels_near(path: Path, colour: tuple[int, int, int], tolerance: int = 6) -> int:
    with Image.open(path) as image:
        rgb = np.asarray(image.convert("RGB"), dtype=np.int64)
    return int(np.all(np.abs(rgb - np.array(colour)) <= tolerance, axis=-1).sum())


def test_tree_plot_shows_the_greedy_policy_over_the_env(tmp_path: Path) -> None:
    """A colour per action with a legend naming the actions, blank cells where no action is preferred, the leaves,
    and the maze drawn in (its walls solid: no cell colour is that dark) for the model's own env."""
    model = ERTSQ("MazeEnv-v0", seed=0).learn(20_000)
    model.save(tmp_path / "maze")
    out = tmp_path / "tree.png"
    assert main(["plot", "--tree", str(tmp_path / "maze.zip"), "--algo", "ertsq", "-o", str(out)]) == 0
    with Image.open(out) as image:
        assert image.size == (650, 700)
    drawn = plot_tree(model, str(out))
    q = model.policy.q_table
    untouched = int(np.sum(q.max(axis=1) == q.min(axis=1)))
    assert drawn.env_id == "MazeEnv-v0" and drawn.greedy.shape == (60, 60)
    assert drawn.legend == ["up", "down", "left", "right", f"no preference ({untouched} cells)",
                            f"tree leaf ({model.tree_model.n_leaves})"]  # fmt: skip
    walls = _pixels_near(out, (38, 38, 38))  # matplotlib's "0.15"
    assert walls > 5_000, walls
    plain = plot_tree(model, str(tmp_path / "plain.png"), env_id="SomethingElse-v0")
    assert plain.env_id is None and plain.legend[:4] == ["action 0", "action 1", "action 2", "action 3"]
    assert _pixels_near(tmp_path / "plain.png", (38, 38, 38)) < walls / 20
    with pytest.raises(SystemExit):  # 4-D CartPole has no 2-D picture
        bounds = ([-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5])
        QLearning("CartPole-v1", bins=4, bounds=bounds).save(tmp_path / "pole")
        main(["plot", "--tree", str(tmp_path / "pole.zip"), "--algo", "qlearning", "-o", str(out)])
