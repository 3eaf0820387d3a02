"""Plan one hand-made scene: T-graph (Alg. 1) and relocation sequence (Alg. 2)."""

import numpy as np

import jaxretrieve as jr


def main() -> None:
    # A row of objects across the shelf at y = 0.2 with 4 cm gaps; the target (0) behind it.
    xs = np.arange(0.05, 0.86, 0.1)
    xy = [[0.45, 0.35]] + [[x, 0.2] for x in xs]
    scene = jr.Scene.create(xy, radius=[0.03] * len(xy), height=[0.065] * len(xy), target=0)
    batch = jr.SceneBatch.from_scenes([scene])
    for rule in jr.EDGE_RULES:
        adj = jr.tgraph(batch, edge_rule=rule)
        plan = jr.relocpath(batch, adj)
        robot = scene.n_objects
        accessible = np.flatnonzero(np.asarray(adj)[0, robot, :robot]).tolist()
        print(
            f"{rule:>5}: accessible {accessible}, relocate {plan.sequences()[0]} "
            f"(target {scene.target} last)"
        )
    print(jr.scene_to_json(scene)["objects"][0])


if __name__ == "__main__":
    main()
