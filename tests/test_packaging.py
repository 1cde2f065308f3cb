"""What a wheel ships: the package as the checkout lays it out (one layout: nothing is mapped), its hyperparameter
files, no top-level ``envs`` module; and every module imports from the installed wheel, where the planner runs too."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sb3_ertsq"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(folder), str(ROOT)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    (built,) = folder.glob("sb3_ertsq-*.whl")
    return built


def test_the_wheel_holds_the_checkouts_files_and_nothing_else(wheel: Path) -> None:
    """Every source file and hyperparameter file of sb3_ertsq/, at the same path; nothing outside sb3_ertsq/."""
    names = {name for name in zipfile.ZipFile(wheel).namelist() if ".dist-info/" not in name}
    tree = {
        path.relative_to(ROOT).as_posix()
        for path in PACKAGE.rglob("*")
        if path.is_file() and "__pycache__" not in path.parts and path.suffix in (".py", ".yml", ".typed")
    }
    assert tree and names == tree
    assert "sb3_ertsq/envs/maze.py" in names and "sb3_ertsq/hyperparams/ertsq.yml" in names
    assert not any(name.startswith("envs/") for name in names)


def test_the_top_level_envs_folder_is_the_packages() -> None:
    """The design card's top-level envs/ is the package's envs folder itself, not a copy."""
    assert (ROOT / "envs").resolve() == (PACKAGE / "envs").resolve()


def test_every_module_imports_from_the_installed_wheel(wheel: Path, tmp_path: Path) -> None:
    """Installed from the wheel (no checkout on the path): every module imports, the hyperparameter files are found
    and a planner process learns."""
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    modules = sorted(
        ".".join(path.relative_to(target).with_suffix("").parts).removesuffix(".__init__")
        for path in (target / "sb3_ertsq").rglob("*.py")
        if path.name != "__main__.py"
    )
    script = f"""
import importlib, sb3_ertsq
assert sb3_ertsq.__file__.startswith({str(target)!r}), sb3_ertsq.__file__
for name in {modules!r}:
    importlib.import_module(name)
from sb3_ertsq.experiment import paper_hyperparams
settings = paper_hyperparams("ertsq", "MazeEnv-v0")
with sb3_ertsq.ERTSQ("MazeEnv-v0", seed=0, planner="lockstep", **settings) as model:
    model.learn(300)
    print(model.planner_process.pid > 0, len(settings) > 5)
"""
    env = {**os.environ, "PYTHONPATH": str(target)}
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["True", "True"]


# what the extras add (pyproject.toml): a module of the base install may import them only where they are used
EXTRAS_ONLY = ("optuna", "psycopg", "rl_zoo3", "sphinx", "myst_parser", "seaborn")


def test_every_module_but_the_zoos_imports_without_the_extras() -> None:
    """``pip install sb3_ertsq`` alone: every module (but ``sb3_ertsq.zoo``, the zoo extra's) imports with the
    extras' packages made unimportable, so the base install's CLI, docs and API never need them to start."""
    script = f"""
import importlib, importlib.abc, pkgutil, sys
class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {EXTRAS_ONLY!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}} (an extra's)")
sys.meta_path.insert(0, Refuse())
import sb3_ertsq
names = [m.name for m in pkgutil.walk_packages(sb3_ertsq.__path__, 'sb3_ertsq.')
         if not m.name.startswith('sb3_ertsq.zoo') and not m.name.endswith('__main__')]
for name in names:
    importlib.import_module(name)
print(len(names))
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-3000:]
    assert int(result.stdout) > 50
