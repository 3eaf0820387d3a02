"""Dev benchmark: the forms of the `vfh` obstacle loop, side by side on one device.

    python -m bench.vfh_variants [--batch 65536] [--n-objects 20]

Prints graphs/s per variant and the number of fused kernels XLA emitted (a kernel count above
the minimum means per-(pair, obstacle) intermediates go through device memory).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import numpy as np

import jaxretrieve as jr
from jaxretrieve import _tgraph


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--batch", type=int, default=65536)
    p.add_argument("--n-objects", type=int, default=20)
    p.add_argument("--repeats", type=int, default=10)
    args = p.parse_args(argv)
    batch = jr.sample_scenes(0, args.batch, args.n_objects)
    settings = dataclasses.replace(jr.TGraphSettings("vfh").resolve(batch), chunk=0)
    print(
        f"# {jax.devices()[0].device_kind} B={args.batch} N={args.n_objects} "
        f"walls={settings.side_points},{settings.back_points}"
    )
    ref = None
    for layout, variadic in (
        ("reduce", False),
        ("reduce", True),
        ("k_major", True),
        ("unrolled", True),
    ):
        one = lambda sh, rb, xy, r, ok, lay=layout, var=variadic: _tgraph._tgraph_vfh_one(  # noqa: E731
            sh, rb, xy, r, ok, settings, layout=lay, variadic=var
        )
        fn = jax.jit(
            lambda b, one=one: jax.vmap(one)(b.shelf_size, b.robot_xy, b.xy, b.radius, b.valid)
        )
        compiled = fn.lower(batch).compile()
        text = compiled.as_text()
        n_fusions = text.count("fusion(") if text else -1
        out = compiled(batch).block_until_ready()
        if ref is None:
            ref = np.asarray(out)
        same = np.array_equal(np.asarray(out), ref)
        ts = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            compiled(batch).block_until_ready()
            ts.append(time.perf_counter() - t0)
        rate = args.batch / float(np.median(ts))
        print(
            f"layout={layout:8} variadic={variadic!s:5} {rate:12.0f} graphs/s "
            f"fusions={n_fusions} same={same}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
