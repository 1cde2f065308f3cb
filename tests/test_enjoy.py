"""``sb3-ertsq enjoy``: finding the model, running it, printing its episodes, recording a GIF (read back)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from sb3_ertsq import ERTSQ, QLearning
from sb3_ertsq.cli import main
from sb3_ertsq.experiment.enjoy import (
    TRAIL_COLOR,
    EnjoySettings,
    enjoy,
    find_model,
    palette_images,
    render_mode_for,
    write_gif,
)
from sb3_ertsq.experiment.registry import ExperimentError

MAZE = "MazeEnv-v0"


@pytest.fixture(scope="module")
def maze_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("maze")
    ERTSQ(MAZE, seed=0).learn(300_000).save(folder / "maze_ertsq")  # a second or two: it then reaches the goal
    return folder


def test_find_model_takes_a_file_a_save_path_or_a_folder(tmp_path: Path) -> None:
    (tmp_path / "a.zip").write_bytes(b"")
    assert find_model(str(tmp_path / "a.zip"), MAZE) == tmp_path / "a.zip"
    assert find_model(str(tmp_path / "a"), MAZE) == tmp_path / "a.zip"
    assert find_model(str(tmp_path), MAZE) == tmp_path / "a.zip"  # the folder's only model
    (tmp_path / "a.checkpoint.zip").write_bytes(b"")
    assert find_model(str(tmp_path), MAZE) == tmp_path / "a.zip"  # checkpoints aside
    (tmp_path / "b.zip").write_bytes(b"")
    with pytest.raises(ExperimentError, match="several models"):
        find_model(str(tmp_path), MAZE)
    (tmp_path / f"{MAZE}.zip").write_bytes(b"")
    assert find_model(str(tmp_path), MAZE) == tmp_path / f"{MAZE}.zip"  # rl-zoo3's name wins
    with pytest.raises(ExperimentError, match="no model at"):
        find_model(str(tmp_path / "missing"), MAZE)


def test_render_mode_follows_the_display_and_the_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert render_mode_for("MountainCar-v0", render=True, record=False) == "rgb_array"
    assert render_mode_for(MAZE, render=False, record=False) is None
    monkeypatch.setenv("DISPLAY", ":0")
    assert render_mode_for("MountainCar-v0", render=True, record=False) == "human"
    assert render_mode_for("MountainCar-v0", render=True, record=True) == "rgb_array"  # frames are needed
    assert render_mode_for(MAZE, render=True, record=False) == "rgb_array"  # the maze has no window


def test_enjoy_prints_the_episodes_of_the_greedy_agent(maze_model: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["enjoy", "--algo", "ertsq", "--env", MAZE, "-f", str(maze_model), "-n", "2000", "--no-render"]) == 0
    out = capsys.readouterr().out
    assert "greedy actions" in out and out.count("episode ") >= 2
    episodes = enjoy(EnjoySettings("ertsq", MAZE, str(maze_model), n_timesteps=2000, render=False), log=lambda line: None)
    lengths = [episode.length for episode in episodes]
    assert sum(lengths) <= 2000 and all(episode.reward > 0 for episode in episodes)  # the goal's +100, every time
    assert str(lengths[0]) in out


def test_record_writes_a_gif_of_the_path_and_the_tree(maze_model: Path, tmp_path: Path) -> None:
    out = tmp_path / "agent.gif"
    settings = EnjoySettings("ertsq", MAZE, str(maze_model), n_timesteps=120, record=str(out), show_tree=True, frame_skip=3)
    enjoy(settings, log=lambda line: None)
    with Image.open(out) as gif:
        assert gif.n_frames == 40 and gif.size == (616, 616)
        gif.seek(39)
        late = np.asarray(gif.convert("RGB"))
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"))
    trail = np.all(np.abs(late.astype(int) - TRAIL_COLOR) <= 8, axis=-1)
    assert trail.sum() > 0 and np.all(np.abs(first.astype(int) - TRAIL_COLOR) > 8, axis=-1).all()  # the path grows


def test_stochastic_actions_and_bad_requests(maze_model: Path, tmp_path: Path) -> None:
    base = ["enjoy", "--algo", "ertsq", "--env", MAZE, "-f", str(maze_model), "-n", "50", "--no-render"]
    assert main([*base, "--stochastic"]) == 0
    for extra in (["--record", str(tmp_path / "a.mp4")], ["--stochastic", "--deterministic"], ["--frame-skip", "0"]):
        with pytest.raises(SystemExit) as caught:
            main([*base, *extra])
        assert caught.value.code == 2
    with pytest.raises(SystemExit):
        main(["enjoy", "--algo", "ertsq", "--env", MAZE, "-f", str(tmp_path / "nothing")])


@pytest.mark.filterwarnings("ignore:.*CartPole-v0 is out of date")
def test_a_model_is_refused_on_another_env_or_by_another_algorithm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Usage errors with the usage line, naming what the file holds and what was asked (never a traceback, never a
    silent run): another env id (--allow-other-env runs it where the spaces are the model's), other spaces, another
    --algo."""
    bounds = ([-2.4, -3.0, -0.21, -3.0], [2.4, 3.0, 0.21, 3.0])
    QLearning("CartPole-v1", seed=0, bins=4, bounds=bounds).learn(300).save(tmp_path / "cart")
    base = ["enjoy", "-f", str(tmp_path / "cart"), "-n", "20", "--no-render"]
    refusals = {
        ("--algo", "qlearning", "--env", "CartPole-v0"): "learned on CartPole-v1, not on CartPole-v0: pass --env CartPole-v1",
        ("--algo", "qlearning", "--env", "CartPole-v0", "--allow-other-env"): None,
        ("--algo", "qlearning", "--env", "MountainCar-v0", "--allow-other-env"): "MountainCar-v0's spaces",
        ("--algo", "ertsq", "--env", "CartPole-v1"): "holds a model of QLearning, not of ERTSQ (--algo ertsq): pass --algo q",
    }  # fmt: skip
    for args, message in refusals.items():
        if message is None:
            assert main([*base, *args]) == 0
            continue
        with pytest.raises(SystemExit) as refused:
            main([*base, *args])
        error = capsys.readouterr().err
        assert refused.value.code == 2 and "usage: sb3-ertsq enjoy" in error and message in error, error
        assert "Traceback" not in error


def test_without_a_window_enjoy_says_that_nothing_is_drawn(
    maze_model: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Rendering asked for (no --no-render) where nothing can be drawn: said once, with what to pass instead."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    QLearning("MountainCar-v0", seed=0, bins=8).learn(300).save(tmp_path / "car")
    for env_id, folder, why in (("MountainCar-v0", tmp_path / "car", "no display"), (MAZE, maze_model, "it has no window")):
        assert main(["enjoy", "--algo", "qlearning" if folder != maze_model else "ertsq", "--env", env_id,
                     "-f", str(folder), "-n", "5"]) == 0  # fmt: skip
        out = capsys.readouterr().out
        assert f"{env_id}: nothing is drawn ({why}); pass --record out.gif" in out, out
        assert main(["enjoy", "--algo", "qlearning" if folder != maze_model else "ertsq", "--env", env_id,
                     "-f", str(folder), "-n", "5", "--no-render"]) == 0  # fmt: skip
        assert "nothing is drawn" not in capsys.readouterr().out


def test_a_gymnasium_env_model_runs(tmp_path: Path) -> None:
    QLearning("MountainCar-v0", seed=0, bins=8).learn(3_000).save(tmp_path / "car")
    episodes = enjoy(
        EnjoySettings("qlearning", "MountainCar-v0", str(tmp_path / "car"), n_timesteps=450, render=False),
        log=lambda line: None,
    )
    assert [episode.length for episode in episodes] == [200, 200]  # greedy on 3,000 steps: the time limit, twice


def _read_gif(path: Path) -> list[np.ndarray]:
    with Image.open(path) as gif:
        frames = []
        for k in range(gif.n_frames):
            gif.seek(k)
            frames.append(np.asarray(gif.convert("RGB")))
        return frames


@pytest.mark.parametrize("n_colours", [3, 256, 300])
def test_gif_frames_come_back_exactly_with_few_colours_and_are_quantized_with_many(tmp_path: Path, n_colours: int) -> None:
    """Frames using <= 256 colours in all are written with their own palette: read back pixel for pixel; with more,
    Pillow's quantizing takes over (palette_images declines) and the GIF is still written."""
    rng = np.random.default_rng(0)
    colours = rng.choice(1 << 24, size=n_colours, replace=False)
    rgb = np.stack([colours >> 16, (colours >> 8) & 255, colours & 255], axis=1).astype(np.uint8)
    frames = [rgb[rng.integers(0, n_colours, size=(24, 32))] for _ in range(5)]
    frames[1] = frames[0].copy()  # an unchanged frame (the writer may merge it with the previous one)
    path = tmp_path / "frames.gif"
    write_gif(frames, path, fps=10)
    assert (palette_images(frames) is None) == (n_colours > 256)
    back = _read_gif(path)
    assert back[0].shape == frames[0].shape
    if n_colours <= 256:
        distinct = [frames[0], *frames[2:]]
        assert len(back) == len(distinct)
        for original, read in zip(distinct, back, strict=True):
            np.testing.assert_array_equal(read, original)
