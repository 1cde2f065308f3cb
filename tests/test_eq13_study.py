"""The eq. 13 study script (scripts/eq13_study.py): its runs, its comparisons, its grids, and a quick run end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scripts_util import load_script

from sb3_ertsq import ERTSQ
from sb3_ertsq.experiment import paper_hyperparams
from sb3_ertsq.experiment.registry import algorithm_class

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "eq13_study.py"


def test_rows_equal_to_the_papers_settings_share_its_run():
    study = load_script(SCRIPT)
    runs = study.planned_runs(["readings"], ["MountainCarEnv-v0", "MazeEnv-v0"])
    # Table I's λ is 0.3 and Table III's 0.9; ν is 0.5 in both: those rows are the first row's run
    car_lambda = next(r for r in study.READINGS if r.label == "λ = 0.3")
    maze_lambda = next(r for r in study.READINGS if r.label == "λ = 0.9")
    assert study.reading_key("MountainCarEnv-v0", car_lambda) == "MountainCarEnv-v0 ertsq"
    assert study.reading_key("MazeEnv-v0", maze_lambda) == "MazeEnv-v0 ertsq"
    assert study.reading_key("MazeEnv-v0", car_lambda) != "MazeEnv-v0 ertsq"
    assert len(runs) == 2 * len(study.READINGS) - 2
    for env_id, algo, overrides in runs.values():
        algorithm_class(algo)(env_id, **paper_hyperparams(algo, env_id, overrides)).close()  # every row builds


def test_compare_needs_intervals_apart():
    study = load_script(SCRIPT)
    reference = (20.0, 15.0, 25.0, 200)
    assert study.compare((10.0, 8.0, 14.0, 200), reference) == "fewer"
    assert study.compare((10.0, 8.0, 15.0, 200), reference) == "overlap"
    assert study.compare((40.0, 26.0, 50.0, 200), reference) == "more"


def test_the_tree_is_the_same_on_every_grid():
    """The grid part keeps σ²_sth in fractions of the range: the tree learnt from the same transitions does not
    depend on the grid. Here: the tree of 20x20 and 80x80 runs fed the same 3,000 recorded transitions."""
    study = load_script(SCRIPT)
    env_id = "MountainCarEnv-v0"
    source = ERTSQ(env_id, seed=0, **paper_hyperparams("ertsq", env_id)).learn(3_000).tree_model
    samples = source.samples()
    trees = []
    for bins in (20, 80):
        model = ERTSQ(env_id, seed=0, **paper_hyperparams("ertsq", env_id, study.grid_overrides("ertsq", env_id, bins)))
        tree = model.tree_model
        for k in range(len(samples["action"])):
            state = samples["state"][k]
            tree.insert(state, int(samples["action"][k]), state + samples["delta"][k], float(samples["reward"][k]), False)
        trees.append(tree)
    assert trees[0].n_leaves == trees[1].n_leaves > 1
    np.testing.assert_array_equal(trees[0].partition_2d(), trees[1].partition_2d())


def test_table_cells_escape_pipes():
    study = load_script(SCRIPT)
    assert study.escape("|ΔQ| relative") == "\\|ΔQ\\| relative"


@pytest.mark.slow
def test_quick_run_and_rerender(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--workers", "1", "--output-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    text = (tmp_path / "study.md").read_text()
    assert "## The readings of eq. 13" in text and "## Grid sensitivity" in text
    assert text.count("| ΔQ accumulated |") == 1 and "| `ERTSQ` |" in text
    assert (tmp_path / "img" / "study_readings.png").read_bytes()[:4] == b"\x89PNG"
    raw = json.loads((tmp_path / "study.json").read_text())
    assert all(np.asarray(run["lengths"]).shape[0] == 2 for run in raw["runs"].values())
    # a hand-written discussion survives a re-render from the JSON
    (tmp_path / "study.md").write_text(text.replace("<!-- end of discussion -->", "Our reading.\n<!-- end of discussion -->"))
    again = subprocess.run(
        [sys.executable, str(SCRIPT), "--from-json", str(tmp_path / "study.json"), "--output-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert again.returncode == 0, again.stderr[-3000:]
    assert "Our reading." in (tmp_path / "study.md").read_text()
