"""Shared benchmark plumbing: machine record, timing, JSON lines, baseline comparison."""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import time
from collections.abc import Callable
from pathlib import Path


def git_state(path: str | os.PathLike | None = None) -> dict:
    """Commit of the checkout that holds `path` (default: this package) and whether it is dirty.

    Outside a git checkout (an installed copy, or a copy sent to another machine) the variables
    BENCH_COMMIT and BENCH_DIRTY ("1"/"0") give them; else both are None.
    """
    if os.environ.get("BENCH_COMMIT"):
        return {
            "commit": os.environ["BENCH_COMMIT"],
            "dirty": os.environ.get("BENCH_DIRTY", "0") not in ("", "0", "false"),
        }
    where = Path(path) if path else Path(__file__).resolve().parent
    try:

        def run(*a: str) -> str:
            return subprocess.run(
                ["git", "-C", str(where), *a],
                capture_output=True,
                text=True,
                timeout=10,
                check=True,
            ).stdout

        commit = run("rev-parse", "HEAD").strip()
        dirty = bool(run("status", "--porcelain", "--untracked-files=no").strip())
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit, "dirty": dirty}


def machine_info() -> dict:
    """Machine, versions and source state recorded with every benchmark row."""
    import jax
    import numpy as np

    import jaxretrieve

    dev = jax.devices()[0]
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "platform": dev.platform,
        "device_kind": dev.device_kind,
        "device_count": jax.device_count(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "numpy": np.__version__,
        "jaxretrieve": jaxretrieve.__version__,
        "jaxretrieve_path": str(Path(jaxretrieve.__file__).resolve().parent),
        **git_state(Path(jaxretrieve.__file__).resolve().parent),
        "hostname": platform.node(),
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "kernel_choice": {
            k: os.environ[v]
            for k, v in (("layout", "BENCH_KERNEL_LAYOUT"), ("short_path", "BENCH_SHORT_PATH"))
            if os.environ.get(v)
        },
    }


def median_time(fn: Callable[[], object], repeats: int, min_time_s: float = 0.0) -> float:
    """Median wall time of fn() over `repeats` runs (at least until min_time_s total)."""
    times = []
    start = time.perf_counter()
    while len(times) < repeats or (time.perf_counter() - start) < min_time_s:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if len(times) >= 1000:
            break
    return statistics.median(times)


def write_jsonl(path: str | None, rows: list[dict]) -> None:
    if not path:
        return
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("a", encoding="utf-8") as f:
        for r in rows:
            f.write(json.dumps(r, sort_keys=True) + "\n")


def compare(rows: list[dict], baseline_path: str, keys: tuple[str, ...], metric: str) -> None:
    """Prints metric ratios (this run / baseline) for rows matching on `keys`."""
    base = {}
    for line in Path(baseline_path).read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            base[tuple(r.get(k) for k in keys)] = r
    print(f"\ncompare with {baseline_path} ({metric}, this / baseline):")
    for r in rows:
        b = base.get(tuple(r.get(k) for k in keys))
        tag = " ".join(f"{k}={r.get(k)}" for k in keys)
        if b is None:
            print(f"  {tag}: no baseline")
        else:
            print(f"  {tag}: {r[metric] / b[metric]:.2f}x")
