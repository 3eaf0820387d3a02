"""Ratios of matching rows of two benchmark result files (JSON lines of `python -m bench ...`).

    python -m bench compare OLD.jsonl NEW.jsonl [--bench tgraph plan generate scaling]

Rows match on their benchmark's configuration keys (below) and the device kind; when a file
holds several rows of one configuration the last one counts. Every printed ratio is a speed-up,
NEW over OLD: rates divide new by old, wall times old by new. Each side's commit (and a `+dirty`
mark) is printed with it, so a ratio always names the two source states it compares.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

# bench -> (configuration keys, [(metric, "rate" | "time")])
SPECS: dict[str, tuple[tuple[str, ...], list[tuple[str, str]]]] = {
    "tgraph": (("impl", "rule", "n_objects", "batch", "chunk"), [("graphs_per_s", "rate")]),
    "plan": (
        ("case", "planner", "replan", "n_objects", "batch"),
        [("plan_scenes_per_s", "rate"), ("end_to_end_scenes_per_s", "rate")],
    ),
    "generate": (
        (
            "n_objects",
            "count",
            "cases",
            "planners",
            "batch_size",
            "shard_size",
            "kernel_path",
            "devices",
            "workers",
            "backend",
        ),
        [("wall_s", "time"), ("instances_per_s", "rate")],
    ),
    "scaling": (
        ("mode", "devices", "batch"),
        [("graphs_per_s", "rate"), ("instances_per_s", "rate")],
    ),
}


def read_rows(path: str | Path) -> list[dict]:
    """The JSON objects of a JSON-lines file (blank lines skipped)."""
    rows = []
    for k, line in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{k}: not a JSON line ({exc.msg})") from exc
    return rows


def _key(row: dict, keys: tuple[str, ...]) -> tuple:
    return tuple(json.dumps(row.get(k), sort_keys=True) for k in (*keys, "device_kind"))


def _source(row: dict) -> str:
    commit = row.get("commit")
    if not commit:
        return "?"
    return commit[:10] + ("+dirty" if row.get("dirty") else "")


def compare_rows(old: list[dict], new: list[dict], benches=None) -> list[dict]:
    """One record per (matching configuration, metric): old, new and the speed-up."""
    out = []
    for bench, (keys, metrics) in SPECS.items():
        if benches and bench not in benches:
            continue
        base = {_key(r, keys): r for r in old if r.get("bench") == bench}
        seen = {}
        for r in new:
            if r.get("bench") == bench:
                seen[_key(r, keys)] = r
        for k, r in seen.items():
            b = base.get(k)
            if b is None:
                continue
            for metric, kind in metrics:
                vo, vn = b.get(metric), r.get(metric)
                if not isinstance(vo, (int, float)) or not isinstance(vn, (int, float)):
                    continue
                if kind == "rate":
                    ratio = vn / vo if vo else math.nan
                else:
                    ratio = vo / vn if vn else math.nan
                out.append(
                    {
                        "bench": bench,
                        "config": {c: r.get(c) for c in keys},
                        "device_kind": r.get("device_kind"),
                        "metric": metric,
                        "old": vo,
                        "new": vn,
                        "speedup": ratio,
                        "old_source": _source(b),
                        "new_source": _source(r),
                    }
                )
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench compare", description=__doc__.split("\n")[0])
    p.add_argument("old")
    p.add_argument("new")
    p.add_argument("--bench", nargs="+", default=None, choices=list(SPECS))
    args = p.parse_args(argv)
    try:
        recs = compare_rows(read_rows(args.old), read_rows(args.new), args.bench)
    except (OSError, ValueError) as exc:
        print(f"bench compare: {exc}")
        return 2
    if not recs:
        print("bench compare: no matching rows")
        return 1
    for r in recs:
        cfg = " ".join(f"{k}={v}" for k, v in r["config"].items() if v is not None)
        print(
            f"{r['bench']:>8} {cfg} [{r['device_kind']}] {r['metric']}: "
            f"{r['old']:.4g} -> {r['new']:.4g}  x{r['speedup']:.2f}  "
            f"({r['old_source']} -> {r['new_source']})"
        )
    return 0
