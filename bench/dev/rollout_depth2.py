"""Research check: does a deeper lookahead close the rollout planner's gap to a 20% reduction?

Depth-2 rollout, task level, Case I: at every pick, each accessible candidate c (T-graph robot
row, Alg. 3's choice included) is scored by 1 + the #relocated of the depth-1 rollout planner
(`planner="rollout"`) run to completion with c removed; the lowest score wins, ties to the
depth-1 planner's own choice (so depth 2 never relocates more than depth 1 where depth 1
succeeds). All (scene, candidate) rollouts of one step run in one `plan_batch` call.

    python bench/dev/rollout_depth2.py N SCENES [SEED] [OUT.jsonl]
"""

import dataclasses
import json
import sys
import time

import numpy as np

import jaxretrieve as jr

n, count = int(sys.argv[1]), int(sys.argv[2])
seed = int(sys.argv[3]) if len(sys.argv) > 3 else 0
out = sys.argv[4] if len(sys.argv) > 4 else None
scenes = jr.sample_scenes(seed, count, n)
valid0 = np.asarray(scenes.valid)
target = np.asarray(scenes.target)
m = valid0.shape[1]
t0 = time.perf_counter()


def with_valid(idx, valid):
    b = scenes
    sub = {f.name: np.asarray(getattr(b, f.name))[idx] for f in dataclasses.fields(b)}
    sub["valid"] = valid
    return jr.SceneBatch(**sub)


base = {p: jr.plan_batch(scenes, jr.PlannerSettings(planner=p)) for p in ("proposed", "rollout")}
ok3, k3 = np.asarray(base["proposed"].success), np.asarray(base["proposed"].n_executed)
ok1, k1 = np.asarray(base["rollout"].success), np.asarray(base["rollout"].n_executed)

valid = valid0.copy()
count2 = np.zeros(count, int)
done = np.zeros(count, bool)
fail = np.zeros(count, bool)
roll = jr.PlannerSettings(planner="rollout")
while not (done | fail).all():
    act = np.flatnonzero(~done & ~fail)
    cur = with_valid(act, valid[act])
    adj = np.asarray(jr.tgraph(cur))
    acc = adj[:, m, :m] & valid[act]
    own = np.asarray(jr.plan_batch(cur, roll).executed)[:, 0]  # depth-1 choice (-1: none)
    # The target accessible: pick it.
    tacc = acc[np.arange(act.size), target[act]]
    pairs = [(i, c) for i in range(act.size) if not tacc[i] for c in np.flatnonzero(acc[i])]
    best = np.where(tacc, target[act], -1)
    if pairs:
        pi = np.array([p[0] for p in pairs])
        pc = np.array([p[1] for p in pairs])
        v = valid[act[pi]].copy()
        v[np.arange(pi.size), pc] = False
        r = jr.plan_batch(with_valid(act[pi], v), roll)
        score = np.where(np.asarray(r.success), 1 + np.asarray(r.n_executed), 1 << 20)
        for i in range(act.size):
            if tacc[i]:
                continue
            sel = pi == i
            if not sel.any():
                continue
            cs, ss = pc[sel], score[sel]
            if ss.min() >= 1 << 20:
                continue
            key = np.lexsort((cs, (cs != own[i]).astype(int), ss))
            best[i] = cs[key[0]]
    for i, o in zip(act, best, strict=True):
        if o < 0:
            fail[i] = True
            continue
        valid[i, o] = False
        count2[i] += 1
        if o == target[i]:
            done[i] = True

ok2 = done
both = ok3 & ok2
row = {
    "what": "rollout_depth2",
    "n": n,
    "count": count,
    "seed": seed,
    "success": {"alg3": ok3.mean(), "depth1": ok1.mean(), "depth2": ok2.mean()},
    "paired_scenes": int(both.sum()),
    "mean_relocated_paired": {
        "alg3": k3[both].mean(),
        "depth1": k1[both].mean(),
        "depth2": count2[both].mean(),
    },
    "depth2_worse_than_depth1": int((count2[ok1 & ok2] > k1[ok1 & ok2]).sum()),
    "wall_s": time.perf_counter() - t0,
}
row = json.loads(json.dumps(row, default=float))
for d in ("depth1", "depth2"):
    a, b = row["mean_relocated_paired"]["alg3"], row["mean_relocated_paired"][d]
    row[f"reduction_{d}"] = 1 - b / a
    row[f"reduction_{d}_obstacles"] = 1 - (b - 1) / (a - 1)
print(json.dumps(row))
if out:
    open(out, "a").write(json.dumps(row) + "\n")
