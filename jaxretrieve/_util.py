"""Small shared utilities of every layer: the one atomic file writer (and the checks of paths to
read or write), the one progress display, the one chunked vmap, and the import of an optional
dependency with a one-line message.

Progress: on a terminal a `rich` bar (done / total, rate, elapsed, ETA); otherwise (a log file,
a pipe, CI) a plain line at least every `PLAIN_INTERVAL_S` seconds from a timer thread, whether
or not work finished since the last one (so a long compilation or a slow batch still shows that
the run is alive), and one at the end of every phase (`Progress.phase`).

Imports nothing of jaxretrieve (the bottom of the layer stack).
"""

from __future__ import annotations

import errno
import importlib
import os
import stat
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from types import ModuleType

import jax

__all__ = [
    "PARENT_POLL_S",
    "PLAIN_INTERVAL_S",
    "MissingExtraError",
    "Progress",
    "atomic_write",
    "map_chunked",
    "output_problem",
    "path_problem",
    "require_extra",
    "start_reaper",
    "watch_parent",
]


def atomic_write(
    path: str | os.PathLike, chunks: Iterable[str | bytes], *, fsync_folder: bool = True
) -> Path:
    """Writes `chunks` (all str or all bytes) to `path` atomically: a hidden temp file in the
    same folder, fsync, rename, then fsync of the folder (so that the rename survives a crash;
    `fsync_folder=False` skips it); the temp file is removed on any failure, so `path` is never
    half-written. A symlink at `path` is followed: its target is written and the link stays.
    Returns the path written."""
    path = Path(os.path.realpath(path))
    folder = path.parent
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
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    if fsync_folder:
        _fsync_folder(folder)
    return path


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


def path_problem(path: str | os.PathLike, want: str = "file") -> str | None:
    """Why `path` cannot be read as a regular file (`want` "file") or a folder ("folder"), in
    words ("no such file", "a symlink loop", "a FIFO, not a regular file", ...); None if it can."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        if os.path.islink(path):
            return f"{path}: a dangling symlink (to {os.readlink(path)})"
        return f"{path}: no such {want}"
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return f"{path}: a symlink loop"
        return f"{path}: cannot be read ({exc.strerror})"
    kinds = (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISREG, "a regular file"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    )
    what = next((name for test, name in kinds if test(st.st_mode)), "not a regular file")
    wanted = "a folder" if want == "folder" else "a regular file"
    if what != wanted:
        return f"{path}: {what}, not {wanted}"
    return None


def output_problem(path: str | os.PathLike) -> str | None:
    """Why a file cannot be written at `path` (checked before the work that produces it): the
    folder is missing or not writable, or `path` exists and is not a regular file (a FIFO,
    /dev/null, a folder: the atomic rename would replace it). None if it can be written."""
    path = Path(path)
    real = Path(os.path.realpath(path))
    if os.path.lexists(path) or os.path.lexists(real):
        problem = path_problem(path, "file")
        if problem is not None and not problem.endswith(": no such file"):
            return problem
    folder = real.parent
    if not folder.is_dir():
        return f"{path}: folder {folder} does not exist"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"{path}: folder {folder} is not writable"
    return None


PLAIN_INTERVAL_S = 5.0
"""Seconds between two plain progress lines (stderr not a terminal)."""


class Progress:
    """Progress of `total` units of work, shown on `stream` (default stderr) when `enabled`.

    Args:
        label: what is being done (shown on every line).
        total: units of the whole phase.
        done: units already done (e.g. skipped by a resume).
        unit: the units' name ("instances", "scenes").
        enabled: False shows nothing.
        interval_s: seconds between plain lines (default `PLAIN_INTERVAL_S`).
        stream: where to write (a file-like object); a terminal gets the rich bar.
    """

    def __init__(
        self,
        label: str,
        total: int,
        done: int = 0,
        *,
        unit: str = "instances",
        enabled: bool = True,
        interval_s: float | None = None,
        stream=None,
    ):
        self.stream = sys.stderr if stream is None else stream
        self.unit = unit
        self.enabled = enabled
        self.interval_s = PLAIN_INTERVAL_S if interval_s is None else interval_s
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._bar = None
        self._task = None
        self._start_phase(label, total, done)
        if not enabled:
            return
        if getattr(self.stream, "isatty", lambda: False)():
            self._bar = self._rich_bar()
        if self._bar is None:
            self._thread = threading.Thread(
                target=self._tick, name="jaxretrieve-progress", daemon=True
            )
            self._thread.start()

    # -- state -------------------------------------------------------------------------------

    def _start_phase(self, label: str, total: int, done: int) -> None:
        self.label, self.total, self.done = label, int(total), int(done)
        self._done0 = self.done
        self._t0 = time.perf_counter()

    def advance(self, n: int = 1) -> None:
        """`n` more units done."""
        with self._lock:
            self.done += int(n)
        if self._bar is not None:
            self._bar.update(self._task, completed=self.done)

    def update(self, done: int, total: int | None = None) -> None:
        """Sets the units done (and the total)."""
        with self._lock:
            self.done = int(done)
            if total is not None:
                self.total = int(total)
        if self._bar is not None:
            self._bar.update(self._task, completed=self.done, total=self.total)

    def phase(self, label: str, total: int, done: int = 0) -> None:
        """Ends the current phase (a final line) and starts a new labelled one."""
        if self.total or self.done:
            self._line(final=True)
        with self._lock:
            self._start_phase(label, total, done)
        if self._bar is not None:
            self._bar.update(self._task, description=label, total=self.total, completed=self.done)

    def close(self) -> None:
        """Stops the display (a final line when plain)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
        else:
            self._line(final=True)
        self.enabled = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- output ------------------------------------------------------------------------------

    def text(self) -> str:
        """The plain progress line (without the newline)."""
        with self._lock:
            done, total, label = self.done, self.total, self.label
            elapsed = time.perf_counter() - self._t0
            rate = (done - self._done0) / elapsed if elapsed > 0 else 0.0
        pct = f" ({100 * done / total:.0f}%)" if total else ""
        eta = f", ETA {(total - done) / rate:.0f} s" if rate > 0 and total > done else ""
        return (
            f"{label}: {done:,}/{total:,} {self.unit}{pct}, {rate:,.1f} {self.unit}/s, "
            f"{elapsed:.0f} s{eta}"
        )

    def _line(self, final: bool = False) -> None:
        if not self.enabled or self._bar is not None:
            return
        print(f"  {self.text()}", file=self.stream, flush=True)

    def _tick(self) -> None:
        while not self._stop.wait(self.interval_s):
            self._line()

    def _rich_bar(self):
        try:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                ProgressColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.text import Text
        except ImportError:  # pragma: no cover - rich is a core dependency
            return None
        unit = self.unit

        class RateColumn(ProgressColumn):
            def render(self, task):
                speed = task.finished_speed or task.speed
                return Text(f"-- {unit}/s" if speed is None else f"{speed:,.1f} {unit}/s")

        bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            RateColumn(),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=Console(file=self.stream),
        )
        bar.start()
        self._task = bar.add_task(self.label, total=self.total, completed=self.done)
        return bar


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


# ----------------------------------------------------------------------------------------------
# Worker processes that do not outlive their parent
# ----------------------------------------------------------------------------------------------

# Worker processes that do not outlive their parent.
#
# `ProcessPoolExecutor` workers (spawned: JAX, MuJoCo and OMPL are not fork-safe) block on their
# call queue; if the parent is killed (kill -9, OOM killer) nobody closes it and they would wait
# for ever, keeping multiprocessing's resource tracker alive too. `watch_parent` starts a daemon
# thread in the worker that polls `os.getppid()` and exits the worker once the parent it was
# started by is gone (its parent pid changes: re-parented to init or a subreaper). Portable POSIX
# (no prctl), a check every `PARENT_POLL_S` seconds. The resource tracker exits by itself when the
# last process holding its pipe (the parent and the workers) is gone.

PARENT_POLL_S = 0.5
"""Seconds between two checks of a worker's parent."""


def watch_parent(parent_pid: int, poll_s: float = PARENT_POLL_S) -> None:
    """In a worker: exit (status 1, no cleanup: the parent that would collect results is gone)
    as soon as `parent_pid` is no longer this process's parent."""

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(poll_s)

    threading.Thread(target=watch, name="jaxretrieve-parent-watch", daemon=True).start()


_REAPER = r"""
import os, signal, sys, time

parent, poll = int(sys.argv[1]), float(sys.argv[2])


def table():
    # pid -> (ppid, start time) of every process (Linux /proc)
    out = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                out[int(name)] = (int(fields[1]), fields[19])
            except (OSError, IndexError, ValueError):
                pass
    return out


def descendants(tab, root):
    kids = {}
    for pid, (ppid, _) in tab.items():
        kids.setdefault(ppid, []).append(pid)
    out, todo = {}, [root]
    while todo:
        for c in kids.get(todo.pop(), []):
            if c != os.getpid():
                out[c] = tab[c][1]
                todo.append(c)
    return out


seen = {}
while os.getppid() == parent:
    seen.update(descendants(table(), parent))
    time.sleep(poll)
tab = table()
for pid, start in seen.items():
    if pid in tab and tab[pid][1] == start:  # the same process, not a reused pid
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
"""


def start_reaper(poll_s: float = 1.0):
    """Starts a small process that, when this process dies without cleaning up (kill -9),
    kills every descendant of it that it saw (Linux; None elsewhere). Used for a local Ray,
    whose node agents outlive a killed driver. Stop it with `.terminate()` after a clean exit.
    """
    import subprocess
    import sys

    if not os.path.isdir("/proc/self"):
        return None
    return subprocess.Popen(
        [sys.executable, "-c", _REAPER, str(os.getpid()), str(poll_s)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # not in the terminal's process group: Ctrl-C leaves it alone
    )
