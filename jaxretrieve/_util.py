"""Small shared utilities of every layer: the one atomic file writer, the one progress bar, the
one chunked vmap, and the import of an optional dependency with a one-line message.

Imports nothing of jaxretrieve (the bottom of the layer stack).
"""

from __future__ import annotations

import importlib
import os
import sys
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from types import ModuleType

import jax

__all__ = ["MissingExtraError", "Progress", "atomic_write", "map_chunked", "require_extra"]


def atomic_write(
    path: str | os.PathLike, chunks: Iterable[str | bytes], *, fsync_folder: bool = False
) -> None:
    """Writes `chunks` (all str or all bytes) to `path` atomically: a hidden temp file in the
    same folder, fsync, rename (and, with `fsync_folder`, fsync of the folder); the temp file is
    removed on any failure, so `path` is never half-written."""
    path = Path(path)
    folder = path.parent or Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        # mkstemp creates 0600; give the file the mode a plain open() would (0666 & ~umask).
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        f = None
        for chunk in chunks:
            if f is None:
                binary = isinstance(chunk, bytes)
                f = os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8")
            f.write(chunk)
        if f is None:
            f = os.fdopen(fd, "wb")
        with f:
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        if fsync_folder:
            _fsync_folder(folder)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _fsync_folder(folder: Path) -> None:
    try:
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


class Progress:
    """A rich progress bar on stderr (done / total, elapsed, ETA, optionally a rate), shown only
    when `enabled` and stderr is a terminal (and rich imports); otherwise every method is a
    no-op and `shown` is False."""

    def __init__(
        self,
        label: str,
        total: int | None = None,
        done: int = 0,
        *,
        rate: str = "",
        enabled: bool = True,
    ):
        self.bar, self.task = None, None
        if not (enabled and sys.stderr.isatty()):
            return
        try:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                ProgressColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as RichProgress
            from rich.text import Text
        except ImportError:
            return

        class RateColumn(ProgressColumn):
            def render(self, task):
                speed = task.finished_speed or task.speed
                return Text(f"-- {rate}/s" if speed is None else f"{speed:,.0f} {rate}/s")

        columns = [TextColumn(label), BarColumn(), MofNCompleteColumn()]
        columns += [RateColumn()] if rate else []
        columns += [TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn()]
        self.bar = RichProgress(*columns, console=Console(stderr=True))
        self.bar.start()
        if total is not None:
            self.task = self.bar.add_task(label, total=total, completed=done)

    @property
    def shown(self) -> bool:
        return self.bar is not None

    def advance(self, n: int) -> None:
        if self.bar is not None and self.task is not None:
            self.bar.advance(self.task, n)

    def update(self, total: int, done: int) -> None:
        if self.bar is None:
            return
        if self.task is None:
            self.task = self.bar.add_task("", total=total)
        self.bar.update(self.task, total=total, completed=done)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def map_chunked(fn: Callable, args: tuple, chunk: int):
    """`jax.vmap(fn)(*args)` over the leading axis, in `lax.map` steps of `chunk` items when
    the batch is larger (bounds the memory of the intermediates); `chunk <= 0`: one vmap."""
    b = args[0].shape[0]
    if chunk <= 0 or b <= chunk:
        return jax.vmap(fn)(*args)
    return jax.lax.map(lambda a: fn(*a), args, batch_size=chunk)


class MissingExtraError(ImportError):
    """An optional dependency is missing; the message names the extra to install."""


def require_extra(module: str, extra: str, *, what: str | None = None) -> ModuleType:
    """Imports `module`, or raises `MissingExtraError` with one line naming the extra, e.g.
    "jaxretrieve.motion needs the 'motion' extra: pip install 'jaxretrieve[motion]' (no module
    named 'mujoco')"."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        missing = getattr(exc, "name", None) or module
        raise MissingExtraError(
            f"{what or module} needs the {extra!r} extra: pip install 'jaxretrieve[{extra}]' "
            f"(no module named {missing!r})"
        ) from None
