"""Atomic file writes of the sim package: `jaxretrieve.atomic_write` (a temporary file in the
same folder, fsynced, then renamed), creating missing parent folders."""

from __future__ import annotations

import os
from pathlib import Path

from jaxretrieve import atomic_write

__all__ = ["atomic_write_bytes", "atomic_write_text"]


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Writes `data` to `path` so that readers see the old file or the whole new one."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(p, [data])


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """`atomic_write_bytes` of UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))
