"""Result pages written by scripts: each script owns a marked section of a Markdown page and rewrites only that.

A section runs from ``<!-- begin: KEY -->`` to ``<!-- end: KEY -->``; :func:`update_section` replaces its body, or
appends the section when the page does not have it yet, so several benchmarks can write one page
(``docs/benchmarks.md``) without overwriting each other.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _markers(key: str) -> tuple[str, str]:
    return f"<!-- begin: {key} -->", f"<!-- end: {key} -->"


def update_section(path: Path, key: str, body: str, title: str) -> None:
    """Write ``body`` as the section ``key`` of the page at ``path`` (created with ``title`` when missing)."""
    begin, end = _markers(key)
    text = path.read_text() if path.exists() else f"# {title}\n"
    section = f"{begin}\n{body.strip()}\n{end}"
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        _, tail = rest.split(end, 1)
        text = head + section + tail
    else:
        text = text.rstrip() + "\n\n" + section + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
