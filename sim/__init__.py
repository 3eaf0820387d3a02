"""sim: batched execution of jaxretrieve plans in MuJoCo (MJX, or MuJoCo's C rollout on a CPU).

    import sim
    from jaxretrieve.motion import instance_seed, plan_with_motion
    result, trajectories = plan_with_motion(scene, settings, seed=instance_seed(0, 20, k))
    outcome = sim.execute_plans([scene.scene(0)], [trajectories], [result.success])
    outcome.scene(0)   # executed success, displaced objects, peak contact force, time ...

Layers: `build_sim_model` (one MuJoCo model per object count N: the motion layer's arm, the
shelf, N free cylinders, a drop zone), `make_schedule` (time-parameterized joint references and
grasp / release steps, padded over B scenes), `execute` (the engines; `execute_jax` is the
jittable MJX core), `execute_plans` (numpy in, numpy out, batches of B). The `simulate` command
is in `sim.cli`. Needs the `sim` extra (mujoco, mujoco-mjx); `jaxretrieve` never imports `sim`.
"""

try:
    import mujoco as _mujoco  # noqa: F401
    from mujoco import mjx as _mjx  # noqa: F401
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError("sim needs MuJoCo and MJX: pip install 'jaxretrieve[sim]'") from exc

from ._api import concat_outcomes as concat_outcomes
from ._api import execute_plans as execute_plans
from ._execute import ENGINES as ENGINES
from ._execute import Outcome as Outcome
from ._execute import default_engine as default_engine
from ._execute import execute as execute
from ._execute import execute_jax as execute_jax
from ._model import SceneFields as SceneFields
from ._model import SimModel as SimModel
from ._model import SimSettings as SimSettings
from ._model import build_sim_model as build_sim_model
from ._model import initial_qpos as initial_qpos
from ._model import scene_fields as scene_fields
from ._schedule import Pick as Pick
from ._schedule import Schedule as Schedule
from ._schedule import make_schedule as make_schedule
from ._schedule import picks_from_trajectories as picks_from_trajectories

__all__ = [
    "ENGINES",
    "Outcome",
    "Pick",
    "SceneFields",
    "Schedule",
    "SimModel",
    "SimSettings",
    "build_sim_model",
    "concat_outcomes",
    "default_engine",
    "execute",
    "execute_jax",
    "execute_plans",
    "initial_qpos",
    "make_schedule",
    "picks_from_trajectories",
    "scene_fields",
]
