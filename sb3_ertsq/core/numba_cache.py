"""numba's on-disk cache for this package's kernels, keyed by a hash of all the package's sources.

numba's ``cache=True`` checks only the source file of the cached function itself: a kernel that calls functions of
another file keeps running its old machine code after that file is edited (an eq. 3 that no longer updated Q was
seen still updating 1,610 entries). So every kernel of ``sb3_ertsq`` (its environments included) is cached under

    <root>/<hash of every .py file of the package>/<folder of the kernel's file>/

and any edit anywhere in the package compiles afresh, in a checkout, an editable install or a wheel alike, while
going back to an earlier version finds its compiled code again. ``<root>`` is ``$SB3_ERTSQ_CACHE_DIR``, else
``$XDG_CACHE_HOME/sb3_ertsq/numba``, else ``~/.cache/sb3_ertsq/numba``; when none is writable, a folder in the
temporary directory. Folders of versions unused for a week are removed.

:func:`install` must run before the first ``@njit(cache=True)`` of the package is decorated: ``sb3_ertsq/__init__.py``
calls it first thing, and every module of the package is imported through it. It adds one locator in front of
numba's own (``numba.core.caching.CacheImpl._locator_classes``, the hook numba's ``NUMBA_CACHE_LOCATOR_CLASSES`` setting
also uses); functions outside the package are not affected.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from numba.core import caching

CACHE_DIR_ENV_VAR = "SB3_ERTSQ_CACHE_DIR"
# numba >= 0.61 names it CacheImpl, earlier versions _CacheImpl
_CACHE_IMPL: Any = vars(caching).get("CacheImpl") or vars(caching)["_CacheImpl"]
# Folders of other versions not used for this long are removed.
MAX_UNUSED_SECONDS = 7 * 24 * 3600


def source_roots() -> list[Path]:
    """The folders holding the package's sources: ``sb3_ertsq`` (its environments included)."""
    return [Path(__file__).resolve().parents[1]]


def source_hash(roots: list[Path]) -> str:
    """A hash of the relative path and content of every ``.py`` file under ``roots``."""
    sha = hashlib.sha256()
    for index, root in enumerate(roots):
        for path in sorted(root.rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            sha.update(f"{index}/{path.relative_to(root).as_posix()}\0".encode())
            sha.update(path.read_bytes())
            sha.update(b"\0")
    return sha.hexdigest()[:20]


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def cache_root() -> Path:
    """The first writable folder of ``$SB3_ERTSQ_CACHE_DIR``, the user's cache folder, the temporary directory."""
    candidates = []
    if os.environ.get(CACHE_DIR_ENV_VAR):
        candidates.append(Path(os.environ[CACHE_DIR_ENV_VAR]))
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        candidates.append((Path(xdg) if xdg else Path.home() / ".cache") / "sb3_ertsq" / "numba")
    candidates.append(Path(tempfile.gettempdir()) / f"sb3_ertsq-numba-{os.getuid() if hasattr(os, 'getuid') else 'user'}")
    for folder in candidates:
        if _writable(folder):
            return folder
    raise OSError(f"no writable folder for numba's cache among {[str(c) for c in candidates]}; set {CACHE_DIR_ENV_VAR}")


class PackageCacheLocator(caching._CacheLocator):
    """Caches the package's kernels under the folder of the package's source hash (module docstring)."""

    roots: list[Path] = []
    version_folder: Path | None = None
    stamp = ""

    def __init__(self, py_func: Any, py_file: str, root_index: int, relative_dir: Path) -> None:
        assert self.version_folder is not None
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(self.version_folder / str(root_index) / relative_dir)

    def get_cache_path(self) -> str:
        return self._cache_path

    def get_source_stamp(self) -> str:
        # The whole package's hash: an edit of any file makes every index of this folder stale.
        return self.stamp

    def get_disambiguator(self) -> str:
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> PackageCacheLocator | None:
        if cls.version_folder is None:
            return None
        path = Path(py_file).resolve()
        for index, root in enumerate(cls.roots):
            if path.is_relative_to(root):
                locator = cls(py_func, py_file, index, path.parent.relative_to(root))
                locator.ensure_cache_path()
                return locator
        return None


def _remove_unused_versions(root: Path, keep: Path) -> None:
    now = time.time()
    for folder in root.iterdir():
        try:
            if folder != keep and folder.is_dir() and now - folder.stat().st_mtime > MAX_UNUSED_SECONDS:
                shutil.rmtree(folder, ignore_errors=True)
        except OSError:
            continue


def _remove_in_tree_caches(roots: list[Path]) -> None:
    """Drop cache files that numba's default locator left beside the sources (they could be stale)."""
    for root in roots:
        for path in root.rglob("__pycache__/*.nb[ic]"):
            try:
                path.unlink()
            except OSError:
                continue


def install() -> Path:
    """Put the package's kernels in the folder of its current sources (idempotent); returns that folder."""
    if PackageCacheLocator.version_folder is not None:
        return PackageCacheLocator.version_folder
    roots = source_roots()
    stamp = source_hash(roots)
    root = cache_root()
    folder = root / stamp
    folder.mkdir(exist_ok=True)
    # the folder's time marks its last use
    os.utime(folder)
    _remove_unused_versions(root, folder)
    _remove_in_tree_caches(roots)
    PackageCacheLocator.roots = roots
    PackageCacheLocator.stamp = stamp
    PackageCacheLocator.version_folder = folder
    if PackageCacheLocator not in _CACHE_IMPL._locator_classes:
        _CACHE_IMPL._locator_classes.insert(0, PackageCacheLocator)
    return folder
