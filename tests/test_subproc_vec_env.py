"""SubprocVecEnv over the package's env ids works as users type it, from a script and from a notebook-like session."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

USE = """
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import sb3_ertsq

venv = make_vec_env("MazeEnv-v0", n_envs=2, vec_env_cls=SubprocVecEnv, seed=0)
model = sb3_ertsq.QLearning("TabularPolicy", venv, seed=0)
model.learn(200)
venv.close()
print("steps", model.num_timesteps)
"""


@pytest.mark.parametrize("start_method", ["forkserver", "fork"])
def test_script_with_main_guard(tmp_path, start_method):
    """A script (with the usual main guard) trains on SubprocVecEnv workers of MazeEnv-v0."""
    body = USE.replace(
        "vec_env_cls=SubprocVecEnv,", f"vec_env_cls=SubprocVecEnv, vec_env_kwargs={{'start_method': '{start_method}'}},"
    )
    script = tmp_path / "train.py"
    script.write_text("def main():\n" + textwrap.indent(body, "    ") + "\n\nif __name__ == '__main__':\n    main()\n")
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "steps 200" in result.stdout


def test_notebook_like_session():
    """Code with no __main__ file (as in a notebook or `python -c`) reaches the env ids inside the workers."""
    result = subprocess.run([sys.executable, "-c", USE], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "steps 200" in result.stdout
