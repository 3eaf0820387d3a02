"""Sample thousands of scenes and build their T-graphs and plans in one batched call."""

import time

import numpy as np

import jaxretrieve as jr


def main(batch_size: int = 4096, n_objects: int = 20) -> None:
    scenes = jr.sample_scenes(seed=0, batch_size=batch_size, n_objects=n_objects)
    for rule in jr.EDGE_RULES:
        jr.tgraph(scenes, rule).block_until_ready()  # compile once
        t0 = time.perf_counter()
        adj = jr.tgraph(scenes, rule).block_until_ready()
        dt = time.perf_counter() - t0
        plan = jr.relocpath(scenes, adj)
        ok = np.asarray(plan.reachable)
        k = np.asarray(plan.n_relocated)[ok]
        print(
            f"{rule:>5}: {batch_size / dt:,.0f} graphs/s, target reachable in {ok.mean():.1%}, "
            f"#relocated {k.mean():.2f} (sd {k.std(ddof=1):.2f})"
        )


if __name__ == "__main__":
    main()
