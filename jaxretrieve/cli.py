"""Command line: `jaxretrieve sample | plan | experiment | generate | dataset verify | demo`.

Every error the user can cause (missing file, invalid JSON or scene, bad option) ends with one
line on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ._util import MissingExtraError
from .geometry import EDGE_RULES, TGraphSettings
from .planning import CASES, PLANNERS, REPLAN_MODES, VOLUME_METRICS, PlannerSettings
from .planning._settings import EXTRA_PLANNERS

EXIT_USAGE = 2
MOTION_MODES = ("none", "ompl")
PLUGIN_GROUP = "jaxretrieve.commands"
"""Entry-point group of CLI plugins: each entry point is a function `add_commands(subparsers)`
that adds subcommands with `set_defaults(run=<function(args) -> int | None>)`
(docs/architecture.md)."""
_TG = TGraphSettings()
_PS = PlannerSettings()


class CliError(Exception):
    """An error to report in one line with exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        raise CliError(message)


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not np.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer seed, got {text!r}") from None
    if not 0 <= v < 2**32:
        raise argparse.ArgumentTypeError(f"seed must be in [0, 2**32), got {v}")
    return v


def _add_settings_options(p: argparse.ArgumentParser) -> None:
    """The T-graph and search-metric options shared by plan, experiment and generate."""
    p.add_argument("--edge-rule", default=_TG.edge_rule, choices=EDGE_RULES)
    p.add_argument("--robot-size", type=_nonneg_float, default=_TG.robot_size)
    p.add_argument("--safety-margin", type=_nonneg_float, default=_TG.safety_margin)
    p.add_argument("--volume-metric", default=_PS.volume_metric, choices=VOLUME_METRICS)


def _add_plugin_commands(sub) -> None:
    """Subcommands of the installed plugins (entry points of `PLUGIN_GROUP`). A plugin that
    fails to load prints nothing; its command (the entry point's name), if used, fails in one
    line."""
    from importlib.metadata import entry_points

    try:
        eps = list(entry_points(group=PLUGIN_GROUP))
    except Exception:  # a broken installation must not break the core CLI
        return
    for ep in eps:
        try:
            ep.load()(sub)
        except Exception as exc:  # noqa: BLE001  (any plugin error: report when used)
            if ep.name in sub.choices:
                continue
            reason = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"

            def broken(args, ep=ep, reason=reason):
                raise CliError(f"command {ep.name!r} ({ep.value}) failed to load: {reason}")

            bp = sub.add_parser(ep.name, help=f"(plugin {ep.value}: failed to load)")
            bp.add_argument("rest", nargs=argparse.REMAINDER)
            bp.set_defaults(run=broken)


def _build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jaxretrieve", description="Target retrieval planning (Nam et al. 2020).")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("sample", help="sample scenes of the paper's distribution to JSON lines")
    s.add_argument("--n-objects", type=_positive_int, default=20)
    s.add_argument("--count", type=_positive_int, default=1000)
    s.add_argument("--seed", type=_seed, default=0)
    s.add_argument("--start-index", type=int, default=0)
    s.add_argument("--out", required=True, help="output file (.jsonl, or .json for one scene)")

    pl = sub.add_parser("plan", help="T-graph and RelocPath for every scene of a file")
    pl.add_argument("file", help="scene file (.json or .jsonl)")
    pl.add_argument("--case", default=_PS.case, choices=CASES)
    pl.add_argument("--motion", default="none", choices=MOTION_MODES)
    pl.add_argument(
        "--motion-seed",
        type=_seed,
        default=0,
        help="--motion ompl: scene i of the file (N objects) is planned with the motion seed "
        "instance_seed(S, N, i); for a file from `sample --seed S --start-index 0` this is the "
        "seed the experiment and datasets use",
    )
    pl.add_argument("--planner", default=_PS.planner, choices=PLANNERS + EXTRA_PLANNERS)
    pl.add_argument("--replan", default=_PS.replan, choices=REPLAN_MODES)
    _add_settings_options(pl)
    _add_beyond_options(pl)
    pl.add_argument("--json", action="store_true", help="one JSON line per scene")

    e = sub.add_parser("experiment", help="the paper's experiment (Tables I-II) at task level")
    e.add_argument("--task-level", action="store_true", help="motion always feasible (required)")
    e.add_argument("--motion", default="none", choices=MOTION_MODES)
    e.add_argument("--n-objects", type=_positive_int, nargs="+", default=[12, 16, 20])
    e.add_argument("--instances", type=_positive_int, default=1000)
    e.add_argument("--seed", type=_seed, default=0)
    e.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    e.add_argument(
        "--planners", nargs="+", default=list(PLANNERS), choices=PLANNERS + EXTRA_PLANNERS
    )
    e.add_argument("--replan", nargs="+", default=list(REPLAN_MODES), choices=REPLAN_MODES)
    _add_settings_options(e)
    _add_beyond_options(e)
    e.add_argument("--json", dest="json_path", default=None, help="write the rows here")
    e.add_argument(
        "--workers",
        type=_positive_int,
        default=2,
        help="processes for --motion ompl (results do not depend on it)",
    )

    g = sub.add_parser(
        "generate", help="generate a dataset: DIR/data/*.parquet, DIR/manifest.json, DIR/README.md"
    )
    g.add_argument("--n-objects", type=_positive_int, nargs="+", default=[20])
    g.add_argument("--count", type=_positive_int, default=1000, help="scenes per N")
    g.add_argument("--case", nargs="+", default=list(CASES), choices=CASES)
    g.add_argument(
        "--planner",
        nargs="+",
        default=[_PS.planner],
        choices=PLANNERS,
        help="the baselines run Cases I and II only",
    )
    g.add_argument("--seed", type=_seed, default=0)
    g.add_argument("--out", required=True, help="dataset folder (created; a rerun resumes)")
    g.add_argument("--shard-size", type=_positive_int, default=100000, help="scenes per shard")
    g.add_argument(
        "--batch-size",
        type=_positive_int,
        default=8192,
        help="scenes per planning batch, over all devices (does not change the files)",
    )
    g.add_argument(
        "--devices",
        type=_positive_int,
        default=None,
        help="local devices (GPUs) each batch is sharded over; default: all (does not "
        "change the files)",
    )
    g.add_argument("--workers", type=_positive_int, default=1, help="shards computed at once")
    g.add_argument("--backend", default="local", choices=["local", "ray"])
    g.add_argument("--motion", default="none", choices=MOTION_MODES)
    g.add_argument("--replan", default=_PS.replan, choices=REPLAN_MODES)
    _add_settings_options(g)
    g.add_argument("--no-progress", action="store_true", help="no progress bar and no summary")

    ds = sub.add_parser("dataset", help="dataset tools (verify)")
    dsub = ds.add_subparsers(dest="dataset_command", required=True, parser_class=_Parser)
    dv = dsub.add_parser("verify", help="re-check a dataset's shards: files, row counts, sha256")
    dv.add_argument("dir", help="dataset folder")

    _add_optimal_parser(sub)

    d = sub.add_parser("demo", help="sample, build T-graphs, plan, print a summary table")
    d.add_argument("--count", type=_positive_int, default=1000, help="scenes per N")
    d.add_argument("--n-objects", type=_positive_int, nargs="+", default=[12, 16, 20])
    d.add_argument("--seed", type=_seed, default=0)
    _add_plugin_commands(sub)
    return p


def _cmd_sample(args) -> None:
    from . import sample_scenes, write_scenes

    out = Path(args.out)
    if out.suffix not in (".jsonl", ".json"):
        raise CliError(f"--out: expected a .jsonl or .json path, got {out}")
    if out.suffix == ".json" and args.count != 1:
        raise CliError("--out: a .json file holds one scene; use .jsonl for --count > 1")
    if not out.parent.exists():
        raise CliError(f"--out: folder {out.parent} does not exist")
    batch = sample_scenes(args.seed, args.count, args.n_objects, start_index=args.start_index)
    metas = [{"seed": args.seed, "index": args.start_index + i} for i in range(batch.batch_size)]
    n = write_scenes(out, batch, meta=metas)
    print(f"wrote {n} scenes (N={args.n_objects}, seed={args.seed}) to {out}", file=sys.stderr)


def _plan_rows(batch, adjacency, result, edge_rule: str, case: str, motion: str):
    adj = np.asarray(adjacency)
    valid = np.asarray(batch.valid)
    seqs = result.sequences()
    for i in range(batch.batch_size):
        n = int(valid[i].sum())
        # Slots of file scenes are a prefix 0..n-1; the robot node is reported as index n.
        m = adj.shape[1] - 1
        a = np.zeros((n + 1, n + 1), bool)
        a[:n, :n] = adj[i, :n, :n]
        a[n, :n] = adj[i, m, :n]
        a[:n, n] = adj[i, :n, m]
        iu, ju = np.nonzero(np.triu(a, 1))
        yield {
            "format": "jaxretrieve.plan/1",
            "scene": i,
            "case": case,
            "motion": motion,
            "edge_rule": edge_rule,
            "n_objects": n,
            "robot_node": n,
            "edges": [[int(x), int(y)] for x, y in zip(iu, ju, strict=True)],
            "accessible": [int(x) for x in np.flatnonzero(a[n, :n])],
            "relocations": [int(x) for x in seqs[i]],
            "n_relocated": len(seqs[i]),
            "success": bool(len(seqs[i]) > 0),
        }


def _planner_settings(args, **extra):
    """PlannerSettings from the shared geometry options (+ extra fields); errors -> CliError."""
    try:
        return PlannerSettings(
            tgraph=TGraphSettings(args.edge_rule, args.robot_size, args.safety_margin),
            volume_metric=args.volume_metric,
            **extra,
        )
    except ValueError as exc:
        raise CliError(str(exc)) from None


def _cmd_plan(args) -> None:

    settings = _planner_settings(
        args,
        planner=args.planner,
        case=args.case,
        replan=args.replan,
        fallback=_fallback(args),
    )
    from . import read_scenes

    scenes = read_scenes(args.file)
    from . import SceneBatch, relocpath, tgraph
    from .planning import plan_scene

    batch = SceneBatch.from_scenes(scenes)
    adjacency = tgraph(batch, args.edge_rule, args.robot_size, args.safety_margin)
    result = relocpath(batch, adjacency)
    out = sys.stdout
    rows = _plan_rows(batch, adjacency, result, args.edge_rule, args.case, args.motion)
    if args.motion == "ompl":
        from .motion._tamp import instance_seed, plan_with_motion, trajectory_to_json
    for i, row in enumerate(rows):
        if args.motion == "ompl":
            motion_seed = instance_seed(args.motion_seed, row["n_objects"], i)
            run, trajectories = plan_with_motion(batch[i], settings, seed=motion_seed)
            row["motion_seed"] = motion_seed
            row["trajectories"] = [trajectory_to_json(t) for t in trajectories]
            row["planning_time_s"] = round(run.planning_time_s, 4)
        else:
            run = plan_scene(batch[i], settings, _task_oracle(args))
        row.update(
            {
                "planner": args.planner,
                "replan": args.replan,
                "executed": run.executed,
                "n_executed": run.n_relocated,
                "executed_success": run.success,
                "failure_reason": run.reason,
                "events": [e.to_json() for e in run.events],
            }
        )
        if args.json:
            out.write(json.dumps(row, separators=(",", ":")) + "\n")
        else:
            seq = " -> ".join(str(x) for x in row["relocations"]) or "unreachable"
            ex = " -> ".join(str(x) for x in run.executed) or "-"
            out.write(
                f"scene {row['scene']}: N={row['n_objects']} accessible={row['accessible']} "
                f"relocate: {seq}; executed ({args.planner}, case {args.case}): {ex} "
                f"{'success' if run.success else 'FAILED: ' + run.reason}\n"
            )


def _progress_bar(label: str):
    """A progress bar when stderr is a terminal, else None (plain lines are printed)."""
    from ._util import Progress

    bar = Progress(label)
    return bar if bar.shown else None


def _cmd_experiment(args) -> None:
    if args.motion == "none" and not args.task_level:
        raise CliError("choose --task-level (motion always feasible) or --motion ompl")
    if args.motion == "ompl" and args.task_level:
        raise CliError("--task-level and --motion ompl exclude each other")
    from .experiments import EXPERIMENT_FORMAT, format_table, run_task_level_experiment

    base = _planner_settings(args, fallback=_fallback(args))

    def progress(row):
        print(
            f"  done: case {row['case']} {row['planner']} ({row['replan']}) N={row['n_objects']}"
            f" in {row['mean_time_s'] * row['instances']:.1f} s",
            file=sys.stderr,
            flush=True,
        )

    t0 = time.perf_counter()
    if args.motion == "ompl":
        from .experiments import run_tamp_experiment

        bar = _progress_bar("TAMP instances")

        def tick(done, total):
            if bar is not None:
                bar.update(total, done)
            elif done % 10 == 0 or done == total:
                print(
                    f"  {done}/{total} instances, {time.perf_counter() - t0:.0f} s",
                    file=sys.stderr,
                    flush=True,
                )

        rows = []
        for j, mode in enumerate(args.replan):
            planners = args.planners if j == 0 else [p for p in args.planners if p == "proposed"]
            if planners:
                rows += run_tamp_experiment(
                    args.n_objects,
                    args.instances,
                    args.seed,
                    args.cases,
                    planners,
                    mode,
                    base,
                    workers=args.workers,
                    progress=tick,
                )
        if bar is not None:
            bar.close()
        what = "TAMP experiment (OMPL RRTConnect motion planning)"
    else:
        rows = run_task_level_experiment(
            args.n_objects,
            args.instances,
            args.seed,
            args.cases,
            args.planners,
            args.replan,
            base,
            progress=progress,
            oracle=args.oracle,
        )
        what = "Task-level experiment (motion always feasible)"
    print(
        f"{what}, seed {args.seed}, {args.instances} instances per cell, "
        f"{time.perf_counter() - t0:.1f} s; #relocated: mean (sd) over successes, target included"
    )
    if args.motion == "ompl":
        from .experiments import format_tamp_table

        print(format_tamp_table(rows))
        print(
            "times in s over successes; cap: instances in which a wall-clock safety cap fired "
            f"(others are bit-reproducible): {sum(r['capped_instances'] for r in rows)} in all; "
            "median total time: "
            + ", ".join(
                f"{r['case']}/{r['planner']}/{r['replan']}/N={r['n_objects']} "
                f"{r['median_time_s'] or 0:.2f}"
                for r in rows
            )
        )
    else:
        print(format_table(rows))
    if args.json_path:
        from ._util import atomic_write

        payload = {
            "format": EXPERIMENT_FORMAT,
            "edge_rule": args.edge_rule,
            "robot_size": args.robot_size,
            "safety_margin": args.safety_margin,
            "volume_metric": args.volume_metric,
            "motion": args.motion,
            "rows": rows,
        }
        atomic_write(args.json_path, [json.dumps(payload, indent=1) + "\n"])


def _cmd_generate(args) -> None:
    from .datasets._dataset import generate

    try:
        base = _planner_settings(args)
        generate(
            args.out,
            n_objects=args.n_objects,
            count=args.count,
            cases=args.case,
            planners=args.planner,
            seed=args.seed,
            shard_size=args.shard_size,
            backend=args.backend,
            workers=args.workers,
            replan=args.replan,
            progress=not args.no_progress,
            batch_size=args.batch_size,
            devices=args.devices,
            settings=base,
            motion=args.motion,
        )
    except ImportError as exc:
        raise CliError(str(exc)) from None


def _cmd_dataset(args) -> int:
    from .datasets._dataset import _open_dir, verify

    problems = verify(args.dir)
    if problems:
        for p in problems:
            print(f"{args.dir}: {p}")
        print(f"jaxretrieve: {args.dir}: {len(problems)} problem(s)", file=sys.stderr)
        return 1
    _, man = _open_dir(args.dir)
    print(
        f"OK {args.dir}: {len(man['shards'])} shard(s), {man['n_rows']} rows; files, row "
        "counts and sha256 match the manifest"
    )
    return 0


def _cmd_demo(args) -> None:
    import jax

    from . import relocpath, sample_scenes, tgraph

    header = (
        f"{'N':>3} {'rule':>6} {'scenes':>7} {'reachable':>10} {'#relocated':>14} "
        f"{'accessible':>11} {'graphs/s':>10}"
    )
    print(f"jaxretrieve demo: seed {args.seed}, device {jax.devices()[0].device_kind}")
    print("Case I, task level: T-graph (Alg. 1) + RelocPath (Alg. 2) on the initial scene")
    print(header)
    for n in args.n_objects:
        batch = sample_scenes(args.seed, args.count, n)
        for rule in ("vfh", "swept"):
            tgraph(batch, rule).block_until_ready()  # compile
            t0 = time.perf_counter()
            adj = tgraph(batch, rule).block_until_ready()
            rate = args.count / (time.perf_counter() - t0)
            res = relocpath(batch, adj)
            k = np.asarray(res.n_relocated)
            ok = np.asarray(res.reachable)
            acc = np.asarray(adj)[:, -1, :].sum(axis=1)
            rel = (
                f"{k[ok].mean():.2f} ({k[ok].std(ddof=1) if ok.sum() > 1 else 0:.2f})"
                if ok.any()
                else "-"
            )
            print(
                f"{n:>3} {rule:>6} {args.count:>7} {100 * ok.mean():>9.1f}% {rel:>14} "
                f"{acc.mean():>11.2f} {rate:>10.0f}"
            )


# ---- beyond the paper: exact minimum, planar oracle, fallback, rollout (docs/optimal.md) ----


def _add_beyond_options(p) -> None:
    """--oracle (task level) and --fallback of `plan` and `experiment`."""
    p.add_argument(
        "--oracle",
        default="always_feasible",
        choices=["always_feasible", "planar"],
        help="task-level motion oracle (planar: the hand must reach the object, docs/optimal.md)",
    )
    p.add_argument(
        "--fallback",
        default=None,
        choices=["none", "motion"],
        help="when the T-graph has no path, pick a planar-reachable object the motion layer can "
        "move (default: motion with --motion ompl, none at task level)",
    )


def _fallback(args) -> str:
    if args.fallback is not None:
        return args.fallback
    return "motion" if args.motion == "ompl" else "none"


def _task_oracle(args):
    from .planning import always_feasible

    if args.oracle == "planar":
        from .geometry._planar import PlanarSettings
        from .planning._optimal import PlanarOracle

        return PlanarOracle(PlanarSettings(args.robot_size, args.safety_margin))
    return always_feasible


def _add_optimal_parser(sub) -> None:
    o = sub.add_parser("optimal", help="exact minimum relocations (planar hand, any path)")
    o.add_argument("file", help="scene file (.json or .jsonl)")
    o.add_argument("--max-removals", type=int, default=5, help="largest removal set searched")
    o.add_argument("--robot-size", type=_nonneg_float, default=TGraphSettings.robot_size)
    o.add_argument("--safety-margin", type=_nonneg_float, default=TGraphSettings.safety_margin)
    o.add_argument(
        "--grasp-offset", type=_nonneg_float, default=None, help="goal radius rho (default r_r)"
    )
    o.add_argument("--json", action="store_true", help="one JSON line per scene")


def _cmd_optimal(args) -> None:
    from . import SceneBatch, read_scenes
    from .geometry._planar import PlanarSettings
    from .planning._optimal import MIN_RELOCATIONS_FORMAT, min_relocations

    if not 0 <= args.max_removals <= 8:
        raise CliError(f"--max-removals: expected 0..8, got {args.max_removals}")
    try:
        ps = PlanarSettings(args.robot_size, args.safety_margin, args.grasp_offset)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    scenes = read_scenes(args.file)
    batch = SceneBatch.from_scenes(scenes)
    res = min_relocations(batch, args.max_removals, ps)
    for i, order in enumerate(res.orders()):
        k = int(res.min_removals[i])
        row = {
            "format": MIN_RELOCATIONS_FORMAT,
            "scene": i,
            "n_objects": scenes[i].n_objects,
            "target": scenes[i].target,
            "min_removals": k if k >= 0 else None,
            "min_relocated": k + 1 if k >= 0 else None,
            "order": order,
            "cut_bound": int(res.cut_bound[i]) if res.cut_bound[i] >= 0 else None,
            "max_removals": args.max_removals,
            "resolution_m": None,
            "geometry": "exact",
            "robot_size": args.robot_size,
            "safety_margin": args.safety_margin,
            "grasp_offset": ps.rho,
        }
        if args.json:
            sys.stdout.write(json.dumps(row, separators=(",", ":")) + "\n")
        else:
            what = (
                f"{k} obstacle(s), order {order} then the target {scenes[i].target}"
                if k >= 0
                else f"more than {args.max_removals} removals"
            )
            sys.stdout.write(f"scene {i}: N={scenes[i].n_objects} minimum: {what}\n")


def main(argv: Sequence[str] | None = None) -> int:
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
        core = {
            "sample": _cmd_sample,
            "plan": _cmd_plan,
            "experiment": _cmd_experiment,
            "generate": _cmd_generate,
            "dataset": _cmd_dataset,
            "demo": _cmd_demo,
            "optimal": _cmd_optimal,
        }
        rc = (core.get(args.command) or args.run)(args)
    except CliError as exc:
        print(f"jaxretrieve: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (ValueError, OSError, MissingExtraError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"jaxretrieve: error: {msg}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("jaxretrieve: interrupted", file=sys.stderr)
        return 130
    return rc if isinstance(rc, int) else 0


if __name__ == "__main__":
    sys.exit(main())
