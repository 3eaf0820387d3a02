"""Task-level measurements for the report (Case I): rollout vs Alg. 3, optimality gaps."""

import json
import sys
import time

import numpy as np

import jaxretrieve as jr

out = open(sys.argv[1], "w")


def emit(row):
    out.write(json.dumps(row) + "\n")
    out.flush()
    print(row, flush=True)


# 1. rollout vs Alg. 3
for n, count in ((20, 2000), (16, 1000), (12, 1000)):
    sc = jr.sample_scenes(0, count, n)
    res = {}
    for planner in ("proposed", "rollout"):
        t = time.time()
        r = jr.plan_batch(sc, jr.PlannerSettings(planner=planner))
        res[planner] = (np.asarray(r.success), np.asarray(r.n_executed))
        emit(
            {
                "what": "rollout_vs_alg3",
                "n": n,
                "count": count,
                "planner": planner,
                "success": float(res[planner][0].mean()),
                "mean_relocated": float(res[planner][1][res[planner][0]].mean()),
                "wall_s": time.time() - t,
            }
        )
    (ok3, k3), (ok, k) = res["proposed"], res["rollout"]
    both = ok & ok3
    emit(
        {
            "what": "rollout_vs_alg3_paired",
            "n": n,
            "both": int(both.sum()),
            "alg3_mean": float(k3[both].mean()),
            "rollout_mean": float(k[both].mean()),
            "reduction_paired": float(1 - k[both].mean() / k3[both].mean()),
            "reduction_means": float(1 - k[ok].mean() / k3[ok3].mean()),
            "worse_where_alg3_ok": int((k[ok3] > k3[ok3]).sum()),
            "rollout_fail_where_alg3_ok": int((~ok[ok3]).sum()),
        }
    )

# 2. optimality gaps
for n, count in ((12, 300), (16, 200), (20, 150)):
    sc = jr.sample_scenes(1, count, n)
    t = time.time()
    best = jr.min_relocations(sc, 3).min_removals
    emit(
        {
            "what": "min",
            "n": n,
            "count": count,
            "wall_s": time.time() - t,
            "hist": np.bincount(best + 1, minlength=5).tolist(),
        }
    )
    has = best >= 0
    for planner, rule in (
        ("proposed", "vfh"),
        ("distance", "vfh"),
        ("vfh", "vfh"),
        ("rollout", "vfh"),
        ("proposed", "swept"),
        ("rollout", "swept"),
    ):
        s = jr.PlannerSettings(planner=planner, tgraph=jr.TGraphSettings(rule))
        r = jr.plan_batch(sc, s)
        ok, k = np.asarray(r.success), np.asarray(r.n_executed)
        both = ok & has
        extra = k[both] - (best[both] + 1)
        emit(
            {
                "what": "gap",
                "n": n,
                "count": count,
                "planner": planner,
                "rule": rule,
                "solved": float(ok.mean()),
                "compared": int(both.sum()),
                "mean_extra": float(extra.mean()),
                "pct_optimal": float(100 * (extra == 0).mean()),
                "below_min": int((extra < 0).sum()),
                "solved_but_min_above_3": int((ok & ~has).sum()),
                "min_above_3": int((~has).sum()),
                "below_min_scenes": np.flatnonzero(both)[extra < 0][:10].tolist(),
            }
        )
