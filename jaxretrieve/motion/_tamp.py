"""Full task and motion planning: the planners of `jaxretrieve` with the OMPL motion oracle, and
the paper's experiment (Tables I-II) with motion planning, run in parallel over processes.

Reproducibility. Scene k of (seed, N) is the same for every planner and case, and so is its
motion seed `instance_seed(seed, N, k)` (common random numbers across the paired cells). Each
instance runs in a fresh `OmplMotionOracle` started with that seed and the instance's time limit
(`OmplMotionOracle.start_instance`), and the oracle's work is deterministic (bounded IK restarts
from seeded generators, RRTConnect queries seeded per query that stop on a validity-check
budget; see `_oracle.py`). An instance's executed sequence, events and trajectories are
therefore a deterministic function of (seed, N, k, planner, case, replan) and the settings, bit
for bit, whatever the worker count or the machine's load, unless a wall-clock safety cap fires
(a query's, a call's, or the instance's 60 s for task and motion planning together): each
instance records the caps that fired (`capped`), and only such instances may differ between runs.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import hashlib
import multiprocessing as mp
import os
import statistics
import time
from collections.abc import Callable, Sequence

import numpy as np

from .._experiment import PAPER_TABLE, PAPER_TIMES
from .._planners import PlannerSettings, PlanResult, WorldState, plan_scene, warm_up_vfh
from .._scene import SceneBatch, sample_scenes
from ._oracle import OmplMotionOracle, Trajectory

__all__ = [
    "TIMING_FIELDS",
    "capped_caps",
    "RecordingOracle",
    "format_tamp_table",
    "instance_seed",
    "plan_with_motion",
    "run_tamp_experiment",
    "trajectory_digest",
    "trajectory_to_json",
]

TIMING_FIELDS = frozenset(
    {
        "mean_time_s",
        "sd_time_s",
        "median_time_s",
        "time_per_action_s",
        "sd_time_per_action_s",
        "time_s",
    }
)
"""Fields of the experiment rows (and of their "runs") that are wall-clock measurements."""


class RecordingOracle:
    """Wraps a motion oracle and keeps the trajectory of every successful pick, in order."""

    def __init__(self, oracle: OmplMotionOracle):
        self.oracle = oracle
        self.trajectories: list[Trajectory] = []

    def __call__(self, state: WorldState, obj: int) -> bool:
        ok = bool(self.oracle(state, obj))
        if ok and self.oracle.last_trajectory is not None:
            self.trajectories.append(self.oracle.last_trajectory)
        return ok


def instance_seed(seed: int, n_objects: int, k: int) -> int:
    """Motion seed of scene k of (seed, N): the same for every planner, case and replan mode."""
    return int(np.random.SeedSequence([int(seed), int(n_objects), int(k)]).generate_state(1)[0])


def trajectory_to_json(tr: Trajectory, decimals: int = 5) -> dict:
    """A trajectory as JSON: object, planning time and joint paths (radians) per segment."""
    return {
        "object": int(tr.obj),
        "planning_time_s": round(float(tr.planning_time_s), 4),
        "segments": [
            {
                "name": s.name,
                "held": None if s.held is None else int(s.held),
                "method": s.method,
                "path": np.round(s.path, decimals).tolist(),
            }
            for s in tr.segments
        ],
    }


def trajectory_digest(trajectories: Sequence[Trajectory]) -> str:
    """SHA-256 (16 hex digits) of the trajectories' objects, segments and float64 joint paths."""
    h = hashlib.sha256()
    for tr in trajectories:
        h.update(f"obj {int(tr.obj)};".encode())
        for s in tr.segments:
            h.update(f"{s.name}/{s.held}/{s.roll}/{s.method};".encode())
            h.update(np.ascontiguousarray(s.path, np.float64).tobytes())
    return h.hexdigest()[:16]


def plan_with_motion(
    scene: SceneBatch,
    settings: PlannerSettings,
    oracle_time_limit_s: float = 30.0,
    oracle: OmplMotionOracle | None = None,
    seed: int = 0,
) -> tuple[PlanResult, list[Trajectory]]:
    """One TAMP run: the planner with the OMPL oracle; returns the plan and its trajectories.

    Args:
        scene: one scene (`SceneBatch` of size 1 or `Scene`).
        settings: planner settings; `settings.time_limit_s` is the instance's limit for task
            and motion planning together, passed into every oracle call and query.
        oracle_time_limit_s: wall-clock safety cap of one oracle call (a new oracle only, with
            the settings' robot_size and safety_margin for its approach directions).
        oracle: the oracle to use (it is restarted with `start_instance`); a new one by default.
        seed: the instance's motion seed; the run is a deterministic function of it, the scene
            and the settings unless a safety cap fires (`oracle.capped`, `result.reason ==
            "time limit"`).
    """
    if oracle is None:
        oracle = _oracle_for(settings, oracle_time_limit_s)
    rec = RecordingOracle(oracle)
    oracle.start_instance(seed, settings.time_limit_s)
    result = plan_scene(scene, settings, rec)
    return result, rec.trajectories


_WARM = {"seed_library": False}


def _oracle_for(settings: PlannerSettings, time_limit_s: float) -> OmplMotionOracle:
    """A fresh oracle whose approach directions use the planner's T-graph r_r and r_s."""
    return OmplMotionOracle(
        time_limit_s=time_limit_s,
        robot_size=settings.robot_size,
        safety_margin=settings.safety_margin,
    )


def _worker_init(parent_pid: int | None = None) -> None:
    from ._rrt import set_ompl_log_level

    set_ompl_log_level("error")
    if parent_pid is not None:  # a process-pool worker: exit with its parent
        from .._workers import watch_parent

        watch_parent(parent_pid)


def _warm_up(scene: SceneBatch, settings: PlannerSettings) -> None:
    """Compiles outside the timings: the planner's kernels for this scene (a task-level run)
    and, once per process, the oracle's seed library. Neither changes any result."""
    plan_scene(scene, settings)
    if settings.planner == "vfh":  # the widened ranges of VFH+ replanning
        warm_up_vfh(scene, settings)
    if not _WARM["seed_library"]:
        OmplMotionOracle().context(scene.scene(0))
        _WARM["seed_library"] = True


def capped_caps(oracle: OmplMotionOracle, result: PlanResult) -> list[str]:
    """The wall-clock safety caps that fired in a run (empty: the run is reproducible)."""
    capped = sorted({where for _, where in oracle.capped})
    if result.reason == "time limit":
        capped.append("instance time limit (planner)")
    return capped


def _run_instance(args) -> dict:
    seed, n, k, settings, oracle_limit = args
    scene = sample_scenes(seed, 1, n, start_index=k)
    _warm_up(scene, settings)
    oracle = _oracle_for(settings, oracle_limit)
    t0 = time.perf_counter()
    result, trajectories = plan_with_motion(
        scene, settings, oracle=oracle, seed=instance_seed(seed, n, k)
    )
    wall = time.perf_counter() - t0
    capped = capped_caps(oracle, result)
    return {
        "n": n,
        "k": k,
        "case": settings.case,
        "planner": settings.planner,
        "replan": settings.replan,
        "success": result.success,
        "n_relocated": result.n_relocated,
        "executed": [int(x) for x in result.executed],
        "n_actions": sum(e.kind in ("removed", "failed") for e in result.events),
        "reason": result.reason,
        "capped": capped,
        "digest": trajectory_digest(trajectories),
        "time_s": wall,
    }


def _stats(xs: list[float]) -> tuple[float | None, float | None]:
    return (
        statistics.fmean(xs) if xs else None,
        statistics.stdev(xs) if len(xs) > 1 else None,
    )


def run_tamp_experiment(
    n_objects: Sequence[int] = (12, 16, 20),
    instances: int = 20,
    seed: int = 0,
    cases: Sequence[str] = ("I", "II"),
    planners: Sequence[str] = ("proposed", "distance", "vfh"),
    replan: str = "always",
    base: PlannerSettings = PlannerSettings(),
    workers: int = 2,
    oracle_time_limit_s: float = 30.0,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict]:
    """Tables I-II with motion planning, one row per (N, case, planner).

    Rows have the fields of `run_task_level_experiment` plus, over the successful instances,
    `sd_time_s`, `median_time_s`, `time_per_action_s` / `sd_time_per_action_s` (mean / sd of
    an instance's total time divided by its #relocated, the paper's "time per action"), the
    paper's `paper_mean_time_s`, `paper_sd_time_s`, `paper_time_per_action_s`,
    `paper_sd_time_per_action_s` (Tables I-II), `capped_instances` (instances in which a
    wall-clock safety cap fired: only these may differ between runs), and `runs`: per instance
    k, success, executed sequence, #actions (pick attempts), failure reason, caps that fired,
    the trajectory digest and the wall time. Everything but `TIMING_FIELDS` is reproducible bit
    for bit for any `workers` (module docstring).
    """
    jobs = []
    for n in n_objects:
        for case in cases:
            for planner in planners:
                if planner != "proposed" and case == "III":
                    continue
                s = dataclasses.replace(base, planner=planner, case=case, replan=replan)
                jobs += [(seed, n, k, s, oracle_time_limit_s) for k in range(instances)]
    out: list[dict] = []
    if workers <= 1:
        _worker_init()
        for i, job in enumerate(jobs):
            out.append(_run_instance(job))
            if progress:
                progress(i + 1, len(jobs))
    else:
        ctx = mp.get_context("spawn")  # mujoco / ompl state must not be forked
        with cf.ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(),)
        ) as ex:
            for i, r in enumerate(ex.map(_run_instance, jobs, chunksize=1)):
                out.append(r)
                if progress:
                    progress(i + 1, len(jobs))
    rows = []
    for n in n_objects:
        for case in cases:
            for planner in planners:
                runs = [r for r in out if (r["n"], r["case"], r["planner"]) == (n, case, planner)]
                if not runs:
                    continue
                ok = [r for r in runs if r["success"]]
                k = [r["n_relocated"] for r in ok]
                t = [r["time_s"] for r in ok]
                per_action = [r["time_s"] / r["n_relocated"] for r in ok if r["n_relocated"]]
                mean_rel, sd_rel = _stats(k)
                mean_t, sd_t = _stats(t)
                mean_pa, sd_pa = _stats(per_action)
                paper = PAPER_TABLE.get((case, planner, n))
                ptime = PAPER_TIMES.get((case, planner, n))
                rows.append(
                    {
                        "case": case,
                        "planner": planner,
                        "replan": replan,
                        "n_objects": n,
                        "instances": len(runs),
                        "seed": seed,
                        "motion": "ompl",
                        "success_rate": len(ok) / len(runs),
                        "mean_relocated": mean_rel,
                        "sd_relocated": sd_rel,
                        "mean_time_s": mean_t,
                        "sd_time_s": sd_t,
                        "median_time_s": statistics.median(t) if t else None,
                        "time_per_action_s": mean_pa,
                        "sd_time_per_action_s": sd_pa,
                        "capped_instances": sum(bool(r["capped"]) for r in runs),
                        "paper_mean_relocated": paper[0] if paper else None,
                        "paper_sd_relocated": paper[1] if paper else None,
                        "paper_success_rate": paper[2] / 100 if paper else None,
                        "paper_mean_time_s": ptime[0] if ptime else None,
                        "paper_sd_time_s": ptime[1] if ptime else None,
                        "paper_time_per_action_s": ptime[2] if ptime else None,
                        "paper_sd_time_per_action_s": ptime[3] if ptime else None,
                        "runs": [
                            {key: v for key, v in r.items() if key not in ("n", "case", "planner")}
                            for r in sorted(runs, key=lambda r: r["k"])
                        ],
                    }
                )
    return rows


def _mean_sd(mean: float | None, sd: float | None, width: int = 12) -> str:
    if mean is None:
        return f"{'-':>{width}}"
    return f"{f'{mean:.2f} ({sd or 0:.2f})':>{width}}"


def format_tamp_table(rows: list[dict]) -> str:
    """Plain-text table with the paper's columns, ours left, the paper's (Tables I-II) right.

    #relocated, total time and time per action are mean (sd) over successful instances; "cap"
    counts instances in which a wall-clock safety cap fired.
    """
    head = (
        f"{'case':>4} {'planner':>8} {'replan':>9} {'N':>3} {'inst':>4} "
        f"{'#relocated':>12} {'success':>7} {'total s':>12} {'s/action':>12} {'cap':>3} | "
        f"{'#relocated':>12} {'success':>7} {'total s':>14} {'s/action':>12}"
    )
    lines = [f"{'ours':^{head.index('|')}}| paper", head, "-" * len(head)]
    for r in rows:
        psucc = r.get("paper_success_rate")
        lines.append(
            f"{r['case']:>4} {r['planner']:>8} {r['replan']:>9} {r['n_objects']:>3} "
            f"{r['instances']:>4} {_mean_sd(r['mean_relocated'], r['sd_relocated'])} "
            f"{100 * r['success_rate']:>6.1f}% {_mean_sd(r['mean_time_s'], r['sd_time_s'])} "
            f"{_mean_sd(r['time_per_action_s'], r.get('sd_time_per_action_s'))} "
            f"{r.get('capped_instances', 0):>3} | "
            f"{_mean_sd(r.get('paper_mean_relocated'), r.get('paper_sd_relocated'))} "
            f"{(f'{100 * psucc:.0f}%' if psucc is not None else '-'):>7} "
            f"{_mean_sd(r.get('paper_mean_time_s'), r.get('paper_sd_time_s'), 14)} "
            f"{_mean_sd(r.get('paper_time_per_action_s'), r.get('paper_sd_time_per_action_s'))}"
        )
    return "\n".join(lines)
