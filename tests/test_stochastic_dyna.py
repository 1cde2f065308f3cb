"""scripts/stochastic_dyna.py: its quick mode runs the three methods on FrozenLake and reports paired differences."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_quick_mode_reports_every_method_and_the_paired_differences() -> None:
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "stochastic_dyna.py"), "--quick"], capture_output=True,
                          text=True, timeout=600, cwd=ROOT)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    rows = [line for line in done.stdout.splitlines() if line.startswith("| ") and "---" not in line]
    methods = [row.split(" | ")[0].removeprefix("| ") for row in rows[1:4]]
    assert methods == ["QLearning", "DynaQ (last-seen model)", "DynaQ (sample model)"]
    assert any(row.startswith("| DynaQ (sample model) - DynaQ (last-seen model) |") for row in rows)
    assert "3 seeds (1000-1002)" in done.stdout
