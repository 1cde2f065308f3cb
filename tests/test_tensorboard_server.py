"""TensorBoard where users look at it: a real ``tensorboard`` server on a run folder written by ``learn()``, read
back through its HTTP API (the scalar tags and values, and the tree's partition image)."""

from __future__ import annotations

import io
import json
import math
import re
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Any

import pytest
from PIL import Image

from sb3_ertsq import ERTSQ

pytestmark = pytest.mark.slow
STEPS = 20_000
TAGS = ("rollout/ep_len_mean", "rollout/ep_rew_mean", "train/td_error", "planning/updates", "tree/n_leaves")


def get(port: int, path: str, **query: str) -> bytes:
    url = f"http://localhost:{port}{path}" + ("?" + urllib.parse.urlencode(query) if query else "")
    with urllib.request.urlopen(url, timeout=10) as response:
        return response.read()


def get_json(port: int, path: str, **query: str) -> Any:
    return json.loads(get(port, path, **query))


@pytest.fixture
def server(tmp_path: Path):
    """A tensorboard server on a folder that one ERTSQ.learn() wrote; yields (port, run name)."""
    ERTSQ("MazeEnv-v0", seed=0, tensorboard_log=str(tmp_path)).learn(STEPS)
    (run,) = [folder.name for folder in tmp_path.iterdir() if folder.is_dir()]
    process = subprocess.Popen(
        [sys.executable, "-m", "tensorboard.main", "--logdir", str(tmp_path), "--port", "0", "--reload_interval", "1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        port = None
        deadline = time.monotonic() + 60
        assert process.stdout is not None
        while port is None and time.monotonic() < deadline:
            line = process.stdout.readline()
            found = re.search(r"http://[^:]+:(\d+)/", line)
            port = int(found.group(1)) if found else None
            assert line or process.poll() is None, "tensorboard exited before serving"
        assert port is not None, "tensorboard did not say where it serves"
        # it loads the event files in the background: wait until the run's scalars are there
        while time.monotonic() < deadline:
            if run in get_json(port, "/data/plugin/scalars/tags"):
                break
            time.sleep(0.5)
        yield port, run
    finally:
        process.terminate()
        process.wait(timeout=30)
        if process.stdout is not None:
            process.stdout.close()


def test_the_server_shows_our_scalars_and_the_partition_image(server) -> None:
    port, run = server
    tags = get_json(port, "/data/plugin/scalars/tags")[run]
    assert set(TAGS) <= set(tags)
    lengths = get_json(port, "/data/plugin/scalars/scalars", run=run, tag="rollout/ep_len_mean")
    steps = [step for _, step, _ in lengths]
    assert steps == sorted(steps) and 0 < steps[-1] <= STEPS
    assert all(math.isfinite(value) and 1 <= value <= 5000 for _, _, value in lengths)  # the maze's episode cap
    leaves = get_json(port, "/data/plugin/scalars/scalars", run=run, tag="tree/n_leaves")
    assert leaves[-1][2] > 1  # the tree has split
    images = get_json(port, "/data/plugin/images/images", run=run, tag="tree/partition")
    assert images and images[-1]["step"] == STEPS
    png = get(port, "/data/plugin/images/individualImage?" + images[-1]["query"])
    image = Image.open(io.BytesIO(png))
    assert image.format == "PNG" and min(image.size) >= 100
