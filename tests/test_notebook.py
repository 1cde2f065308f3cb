"""The notebooks (notebooks/tutorial.ipynb, notebooks/toy_text.ipynb) run end to end in a real Jupyter kernel, as a
reader runs them."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOK = NOTEBOOKS / "tutorial.ipynb"


def run_notebook(path: Path, workdir: Path) -> str:
    """Execute the notebook at ``path`` in a real kernel (from ``workdir``); the text its cells printed."""
    notebook = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        notebook, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(workdir)}}
    )
    client.execute()
    return "\n".join(
        output.get("text", "")
        for cell in notebook.cells
        if cell.cell_type == "code"
        for output in cell.get("outputs", [])
        if output.get("output_type") == "stream"
    )


@pytest.mark.slow
def test_the_tutorial_runs_and_says_what_it_shows(tmp_path: Path) -> None:
    text = run_notebook(NOTEBOOK, tmp_path)
    assert "leaves" in text and "reached the goal: True" in text
    assert "qlearning" in text and "ertsq" in text and "rollout/ep_len_mean" in text


@pytest.mark.slow
def test_the_toy_text_notebook_runs_and_its_figures_are_exact_returns(tmp_path: Path) -> None:
    text = run_notebook(NOTEBOOKS / "toy_text.ipynb", tmp_path)
    optimum, learnt = (float(v) for v in re.search(r"optimum: ([\d.]+), the learnt greedy policy: ([\d.]+)", text).groups())
    assert optimum == pytest.approx(0.740, abs=1e-3) and 0.0 <= learnt <= optimum + 1e-9
    assert "DynaQ transition_model='last'" in text and "DynaQ transition_model='sample'" in text
    assert re.search(r"optimum: -0\.04\d+, learnt: -0\.\d+", text), text
