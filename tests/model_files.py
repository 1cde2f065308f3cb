"""Helpers for tests that take model files apart and put them back together (damaged, edited, from older versions)."""

from __future__ import annotations

import io
import json
import zipfile
from typing import Any


def saved(model: Any) -> bytes:
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


def members(raw: bytes) -> list[str]:
    return zipfile.ZipFile(io.BytesIO(raw)).namelist()


def rewrite(raw: bytes, replace: dict[str, bytes]) -> bytes:
    """The zip ``raw`` with some members' contents replaced, or added."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(raw)) as source, zipfile.ZipFile(out, "w") as target:
        for name in source.namelist():
            target.writestr(name, replace.get(name, source.read(name)))
        for name, content in replace.items():
            if name not in source.namelist():
                target.writestr(name, content)
    return out.getvalue()


def data_of(raw: bytes) -> dict[str, Any]:
    return json.loads(zipfile.ZipFile(io.BytesIO(raw)).read("data"))


def with_data(raw: bytes, data: dict[str, Any]) -> io.BytesIO:
    return io.BytesIO(rewrite(raw, {"data": json.dumps(data).encode()}))
