"""Worker processes that do not outlive their parent.

`ProcessPoolExecutor` workers (spawned: JAX, MuJoCo and OMPL are not fork-safe) block on their
call queue; if the parent is killed (kill -9, OOM killer) nobody closes it and they would wait
for ever, keeping multiprocessing's resource tracker alive too. `watch_parent` starts a daemon
thread in the worker that polls `os.getppid()` and exits the worker once the parent it was
started by is gone (its parent pid changes: re-parented to init or a subreaper). Portable POSIX
(no prctl), a check every `PARENT_POLL_S` seconds. The resource tracker exits by itself when the
last process holding its pipe (the parent and the workers) is gone.
"""

from __future__ import annotations

import os
import threading
import time

__all__ = ["PARENT_POLL_S", "watch_parent"]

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
