"""What a wheel ships: every package of the source tree is listed in pyproject.toml (an unlisted one imports in a
checkout and an editable install, and is missing from the wheel)."""

from __future__ import annotations

from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python 3.11+
ROOT = Path(__file__).resolve().parents[1]


def test_every_package_of_the_tree_is_in_the_wheel_list() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    folders = {"sb3_ertsq": ROOT / "sb3_ertsq", **{name: ROOT / path for name, path in config["package-dir"].items()}}
    found = {"sb3_ertsq"}
    for init in (ROOT / "sb3_ertsq").rglob("__init__.py"):
        parts = init.parent.relative_to(ROOT).parts
        if "__pycache__" not in parts:
            found.add(".".join(parts))
    found |= {name for name, folder in folders.items() if (folder / "__init__.py").exists()}
    assert found - listed == set(), "packages missing from [tool.setuptools] packages"
    stale = [name for name in listed if not folders.get(name, ROOT / name.replace(".", "/")).is_dir()]
    assert stale == [], "listed packages without a folder"
