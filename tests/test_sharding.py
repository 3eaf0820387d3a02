"""Sharding over devices: 4 (fake CPU) devices give the same T-graphs and plans as 1."""

import json
import os
import subprocess
import sys

import pytest

SCRIPT = r"""
import json, sys, numpy as np, jax, jaxretrieve as jr
full = sys.argv[1] == "full"
from jaxretrieve.planning._sharding import batch_mesh, plan_batch_sharded, tgraph_sharded
assert jax.device_count() == 4, jax.devices()
out = {}
for b in ((64, 61) if full else (13,)):  # 61, 13: not a multiple of 4 (padding path)
    scenes = jr.sample_scenes(3, b, 16)
    for rule in (jr.EDGE_RULES if full else ("vfh",)):  # vfh: the static wall-disk counts
        one = np.asarray(jr.tgraph(scenes, rule))
        four = tgraph_sharded(scenes, rule)
        assert len(four.sharding.device_set) == 4 or b % 4, four.sharding
        out[f"tgraph-{rule}-{b}"] = bool(np.array_equal(one, np.asarray(four)))
    for case in (("I", "II", "III") if full else ("II",)):
        s = jr.PlannerSettings(case=case)
        a = jr.plan_batch(scenes, s)
        c = plan_batch_sharded(scenes, s, slots=8)
        out[f"plan-{case}-{b}"] = all(
            np.array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(c, f)))
            for f in ("executed", "n_executed", "success", "initial_plan", "n_initial"))
    mesh1 = batch_mesh(jax.devices()[:1])
    out[f"mesh1-{b}"] = bool(np.array_equal(np.asarray(tgraph_sharded(scenes, mesh=mesh1)),
                                             np.asarray(jr.tgraph(scenes))))
print(json.dumps(out))
"""


def _run(mode: str) -> dict:
    env = dict(
        os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu"
    )
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, mode], env=env, capture_output=True, text=True, timeout=900
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_four_fake_devices_match_one():
    result = _run("quick")
    assert result and all(result.values()), result


@pytest.mark.slow
def test_four_fake_devices_match_one_all_cases():
    result = _run("full")
    assert result and all(result.values()), result
