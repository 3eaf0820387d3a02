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
