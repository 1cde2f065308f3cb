"""numba's cache never runs kernels compiled from older sources: editing any file of the package compiles afresh."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import sb3_ertsq
from sb3_ertsq.core import numba_cache

ROOT = Path(__file__).resolve().parents[1]
# Learns a little with QLearning and reports what its compiled step did and where it came from.
PROBE = """
import json, sb3_ertsq
model = sb3_ertsq.QLearning("MountainCarEnv-v0", seed=0)
model.learn(3000)
kernel = model._step_kernel()
print(json.dumps({
    "package": sb3_ertsq.__file__,
    "updated_entries": int((model.q_table != 0).sum()),
    "cache_hits": sum(kernel.stats.cache_hits.values()),
    "cache_misses": sum(kernel.stats.cache_misses.values()),
}))
"""


def copy_package(target: Path) -> Path:
    """The package as a checkout lays it out (the same layout as an installed wheel): ``sb3_ertsq/`` alone."""
    package = target / "sb3_ertsq"
    shutil.copytree(ROOT / "sb3_ertsq", package, ignore=shutil.ignore_patterns("__pycache__"))
    return package


def probe(pythonpath: Path, cache: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(pythonpath), numba_cache.CACHE_DIR_ENV_VAR: str(cache)}
    result = subprocess.run(
        [sys.executable, "-c", PROBE], cwd=pythonpath, env=env, capture_output=True, text=True, timeout=600, check=True
    )
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_editing_a_called_file_recompiles_the_kernels_that_call_it(tmp_path: Path) -> None:
    """An edit of eq. 3 in common/kernels.py reaches QLearning's step, whose own file is unchanged."""
    package = copy_package(tmp_path / "checkout")
    cache = tmp_path / "cache"
    first = probe(tmp_path / "checkout", cache)
    assert Path(first["package"]).resolve().is_relative_to(package.resolve())
    assert first["updated_entries"] > 0 and first["cache_misses"] > 0
    second = probe(tmp_path / "checkout", cache)
    # the unchanged package loads its compiled kernels instead of compiling them again
    assert second["cache_hits"] > 0 and second["cache_misses"] == 0
    assert second["updated_entries"] == first["updated_entries"]
    kernels = package / "common" / "kernels.py"
    source = kernels.read_text()
    assert source.count("    step = learning_rate * delta") == 1
    kernels.write_text(source.replace("    step = learning_rate * delta", "    step = 0.0 * delta"))
    edited = probe(tmp_path / "checkout", cache)
    assert edited["cache_misses"] > 0 and edited["cache_hits"] == 0
    assert edited["updated_entries"] == 0


def test_the_cache_folder_is_keyed_by_the_package_sources(tmp_path: Path) -> None:
    """The hash covers every source file: changing one byte of any file gives another folder name."""
    package = copy_package(tmp_path)
    before = numba_cache.source_hash([package])
    target = package / "core" / "rng.py"
    target.write_text(target.read_text() + "\n")
    assert numba_cache.source_hash([package]) != before
    assert numba_cache.PackageCacheLocator.version_folder is not None
    assert numba_cache.PackageCacheLocator.version_folder.name == numba_cache.source_hash(numba_cache.source_roots())


def test_the_package_kernels_use_the_package_locator() -> None:
    """Every cached kernel of the package (the envs' too) is located by the package's locator, none beside the sources."""
    from sb3_ertsq.common.kernels import q_update
    from sb3_ertsq.vec_env.native_kernels import vec_step

    for kernel in (q_update, vec_step):
        locator = kernel._cache._impl.locator
        assert isinstance(locator, numba_cache.PackageCacheLocator)
        assert Path(locator.get_cache_path()).is_relative_to(numba_cache.PackageCacheLocator.version_folder)
    in_tree = [p for root in numba_cache.source_roots() for p in root.rglob("__pycache__/*.nbi")]
    assert in_tree == []
    assert sb3_ertsq.__file__
