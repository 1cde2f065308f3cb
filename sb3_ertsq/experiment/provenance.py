"""Where a run ran: the code's commit, the machine and the versions, recorded beside every result."""

from __future__ import annotations

import os
import platform
import re
import subprocess
import time
from importlib import metadata
from pathlib import Path

# Packages whose versions a run's record carries.
VERSIONED = ("sb3-ertsq", "stable-baselines3", "gymnasium", "numba", "numpy", "torch", "tensorboard")
REPOSITORY = Path(__file__).resolve().parents[2]


# The committed experiment outputs (records, logs): a run into its own results folder changes them, not the code
OUTPUTS = "experiments/results"


def code_state(root: Path = REPOSITORY) -> dict[str, str | bool | None]:
    """The checkout's full commit and whether its tracked files are unchanged (``None`` for both outside a checkout);
    the committed experiment outputs under :data:`OUTPUTS` do not count (resuming an experiment in its own results
    folder appends to its log there)."""
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, check=True, timeout=30
        ).stdout.strip()
        changes = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--", ".", f":(exclude){OUTPUTS}"],
            capture_output=True,
            text=True,
            check=True,
            timeout=30,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "clean": None}
    return {"commit": commit, "clean": not changes}


def git_commit(root: Path = REPOSITORY) -> str:
    """The short commit of the checkout at ``root``, marked when tracked files have uncommitted changes."""
    state = code_state(root)
    if state["commit"] is None:
        return "unknown"
    short = str(state["commit"])[:7]
    return short if state["clean"] else f"{short} + uncommitted changes"


def cpu_name() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    try:
        names = re.findall(r"^model name\s*:\s*(.+)$", Path("/proc/cpuinfo").read_text(), flags=re.M)
    except OSError:
        names = []
    return names[0].strip() if names else (platform.processor() or "unknown")


def versions() -> dict[str, str]:
    """The versions of Python and of the packages a run depends on."""
    from sb3_ertsq.version import __version__

    found = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "not installed"
    found["sb3-ertsq"] = __version__
    return found


def machine() -> dict[str, str | int | None]:
    """The machine and the code a run ran on: CPU, cores, OS, the commit and the date."""
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "cpu": cpu_name(),
        "logical_cores": os.cpu_count(),
        "usable_cores": usable,
        "os": platform.platform(),
        "python": platform.python_version(),
        "commit": git_commit(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
