"""The mutation check's list stays applicable: every mutant's line exists exactly once in today's sources."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("mutation_check", ROOT / "scripts" / "mutation_check.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    # dataclasses look the module up in sys.modules while the file runs
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


MUTANTS = _load().MUTANTS


@pytest.mark.parametrize("mutant", MUTANTS, ids=[m.key for m in MUTANTS])
def test_every_mutant_applies_to_the_sources(mutant, tmp_path: Path) -> None:
    """The mutant's original text occurs once in its file, and the mutated file still compiles."""
    source = (ROOT / mutant.path).read_text()
    assert source.count(mutant.original) == 1
    compile(source.replace(mutant.original, mutant.mutated), mutant.path, "exec")


def test_the_mutants_cover_every_method_and_shared_piece() -> None:
    """The list covers every method's file and the shared pieces (eq. 3, eq. 13, the tree, I_R, the planner process,
    the representation)."""
    files = {m.path for m in MUTANTS}
    assert len(MUTANTS) >= 15 and len({m.key for m in MUTANTS}) == len(MUTANTS)
    for needed in (
        "common/kernels.py", "models/experience_table.py", "er_q_learning/er_q_learning.py", "models/dyna_model.py",
        "models/tree/kernels.py", "models/state_memory.py", "planning/tree_planning.py", "planning/action_selection.py",
        "q_learning/q_learning.py", "planning/process/kernels.py", "representation/uniform_grid.py",
        "prioritized_erts_q/sweeping.py", "models/sample_model.py", "representation/tile_coding.py",
        "planning/tree_partition.py", "common/traces.py",
    ):  # fmt: skip
        assert any(path.endswith(needed) for path in files), needed
