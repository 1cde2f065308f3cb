"""Writing a file so that a crash never leaves it half-written: a temporary file beside it, then one rename.

:func:`atomic_write` writes the path it is given: a symbolic link there is replaced by the new file, never followed
(in a shared folder, a link planted where a model is saved would otherwise redirect the write to wherever it points).
It keeps the mode of the regular file it replaces (a new file, or one replacing a link, gets the usual ``0o666`` less
the umask), and removes temporary files that earlier writes left behind when their process was killed midway. Each
temporary file carries its writer's process id, so a live writer's file is never touched.
"""

from __future__ import annotations

import os
import re
import stat
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

# A temporary file without a process id (written before ids were added) is stale after this long.
STALE_SECONDS = 3600


def _umask() -> int:
    """The process's umask, read without changing it where /proc allows (os.umask sets it to read it)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    current = os.umask(0o022)
    os.umask(current)
    return current


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(target: Path) -> list[Path]:
    """Delete the temporary files of ``target`` left by writers that died; returns the files removed."""
    pattern = re.compile(rf"^\.{re.escape(target.name)}\.(?:(\d+)\.)?[A-Za-z0-9_]+\.tmp$")
    removed: list[Path] = []
    try:
        candidates = list(target.parent.iterdir())
    except OSError:
        return removed
    for path in candidates:
        match = pattern.match(path.name)
        if match is None:
            continue
        pid = match.group(1)
        try:
            stale = (not _alive(int(pid))) if pid else time.time() - path.stat().st_mtime > STALE_SECONDS
            if stale and int(pid or 0) != os.getpid():
                path.unlink()
                removed.append(path)
        except OSError:
            continue
    return removed


def atomic_write(path: str | os.PathLike[str], write: Callable[[IO[Any]], None], text: bool = False) -> Path:
    """Write ``path`` with ``write(handle)`` atomically; returns the file written (a link at ``path`` is replaced)."""
    target = Path(path)
    if target.is_dir() and not target.is_symlink():
        raise IsADirectoryError(f"{target} is a directory, not a file to write")
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(target)
    try:
        existing = target.lstat()
        mode = stat.S_IMODE(existing.st_mode) if stat.S_ISREG(existing.st_mode) else 0o666 & ~_umask()
    except FileNotFoundError:
        mode = 0o666 & ~_umask()
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "w" if text else "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
            if hasattr(os, "fchmod"):
                os.fchmod(handle.fileno(), mode)
        os.replace(tmp_name, target)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return target
