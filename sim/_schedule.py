"""Time parameterization of planned picks: joint knots, switch steps and the per-scene fields.

A plan's picks (`Pick`: the object and its segments' joint waypoints, as
`jaxretrieve.motion.Trajectory` or a `--motion ompl` dataset stores them) become a piecewise-linear
joint reference q(t) through the waypoints, each piece at constant speed, as fast as the limits
allow: every joint at most `max_joint_speed_rad_s`, and in the segments near the objects
(`slow_segments`: into the shelf, onto the grasp, the lift and out) the grasp site at most
`max_hand_speed_m_s` (its straight-line distance between the piece's end points, from forward
kinematics). The arm
dwells `grasp_dwell_s` at the grasp and at the drop; the grip weld switches on at the end of the
first dwell and off (the park weld on) at the end of the second. `settle_s` of stillness come
first, and as much after the last pick.

Schedules of B scenes are padded to common sizes (`Schedule`): knots with time +inf after a
scene's last knot, picks with object -1; `n_steps` (B,) is each scene's length in steps.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import mujoco
import numpy as np

from ._model import SimModel, initial_qpos, scene_fields

__all__ = ["Pick", "Schedule", "make_schedule", "picks_from_trajectories"]

NEVER = np.iinfo(np.int32).max // 2
"""Step index of an event that never happens (padding)."""


@dataclasses.dataclass(frozen=True)
class Pick:
    """One planned pick and place.

    Attributes:
        obj: object index.
        segments: (name, held object or None, (K, 6) joint waypoints) in order; consecutive
            segments share their end points.
    """

    obj: int
    segments: tuple[tuple[str, int | None, np.ndarray], ...]


def picks_from_trajectories(trajectories) -> list[Pick]:
    """`Pick`s from `jaxretrieve.motion.Trajectory` objects (or anything with obj/segments)."""
    return [
        Pick(int(t.obj), tuple((s.name, s.held, np.asarray(s.path, float)) for s in t.segments))
        for t in trajectories
    ]


@dataclasses.dataclass(frozen=True)
class Schedule:
    """Padded schedules of B scenes (numpy; see the module docstring).

    Attributes:
        knot_t: (B, K) knot times (s), +inf after a scene's last knot.
        knot_q: (B, K, 6) joint knots (the last one repeated in the padding).
        grip_on: (B, N) step at which object i's grip weld switches on (NEVER: not picked).
        release: (B, N) step at which it switches off and the park weld on.
        pick_start: (B, P) first step of pick p (NEVER: padding); pick_obj: (B, P) its object.
        n_steps: (B,) steps of each scene.
        qpos0: (B, nq) initial qpos; xyz0: (B, N, 3) initial object centres.
        drop_xyz: (B, N, 3) object centre at the release as planned (NaN: not picked).
        fields: the per-scene model fields (`SceneFields`).
        target: (B,) target index.
        planned_success: (B,) bool, the plan's success.
    """

    knot_t: np.ndarray
    knot_q: np.ndarray
    grip_on: np.ndarray
    release: np.ndarray
    pick_start: np.ndarray
    pick_obj: np.ndarray
    n_steps: np.ndarray
    qpos0: np.ndarray
    xyz0: np.ndarray
    drop_xyz: np.ndarray
    fields: object
    target: np.ndarray
    planned_success: np.ndarray

    @property
    def batch_size(self) -> int:
        return int(self.n_steps.shape[0])


def _pose(data: mujoco.MjData, body: int) -> tuple[np.ndarray, np.ndarray]:
    return data.xpos[body].copy(), data.xquat[body].copy()


def _rel(pa, qa, pb, qb) -> tuple[np.ndarray, np.ndarray]:
    """Pose of frame b in frame a."""
    qinv = np.zeros(4)
    mujoco.mju_negQuat(qinv, qa)
    p = np.zeros(3)
    mujoco.mju_rotVecQuat(p, pb - pa, qinv)
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, qinv, qb)
    return p, q


def _check_picks(picks: Sequence[Pick], n: int, k: int) -> None:
    seen = set()
    for p in picks:
        if not isinstance(p, Pick):
            raise ValueError(f"scene {k}: expected Pick objects, got {type(p).__name__}")
        if not 0 <= p.obj < n:
            raise ValueError(f"scene {k}: pick of object {p.obj} out of range [0, {n})")
        if p.obj in seen:
            raise ValueError(f"scene {k}: object {p.obj} is picked twice")
        seen.add(p.obj)
        held = [h for _, h, _ in p.segments]
        if p.obj not in held:
            raise ValueError(f"scene {k}: pick of object {p.obj} never holds it")
        if any(h is not None and h != p.obj for h in held):
            raise ValueError(f"scene {k}: pick of object {p.obj} holds another object")
        for name, _, path in p.segments:
            if path.ndim != 2 or path.shape[1] != 6 or path.shape[0] < 1:
                raise ValueError(
                    f"scene {k}: segment {name!r} of object {p.obj}: expected a (K, 6) joint "
                    f"path, got shape {path.shape}"
                )
            if not np.isfinite(path).all():
                raise ValueError(f"scene {k}: segment {name!r} of object {p.obj}: NaN or inf")


def make_schedule(
    sm: SimModel,
    scenes: Sequence,
    picks: Sequence[Sequence[Pick]],
    planned_success: Sequence[bool] | None = None,
) -> Schedule:
    """Schedules of B scenes for the model `sm` (all scenes have `sm.n_objects` objects).

    Args:
        sm: the simulation model.
        scenes: B `jaxretrieve.Scene`s (shelf and p_R must be the model's).
        picks: per scene, its picks in order (may be empty).
        planned_success: per scene, the plan's success (default all False).

    Raises:
        ValueError: wrong object count, shelf or p_R, bad picks (range, NaN, shapes).
    """
    s = sm.settings
    if len(scenes) != len(picks):
        raise ValueError(f"scenes and picks: {len(scenes)} scenes but {len(picks)} pick lists")
    if len(scenes) == 0:
        raise ValueError("scenes: expected at least one scene")
    n, dt = sm.n_objects, s.timestep_s
    data = mujoco.MjData(sm.model)
    rows = []
    for k, (sc, pk) in enumerate(zip(scenes, picks, strict=True)):
        if sc.n_objects != n:
            raise ValueError(f"scene {k}: {sc.n_objects} objects, the model has {n}")
        if not (
            np.allclose(sc.shelf_size, sm.shelf_size) and np.allclose(sc.robot_xy, sm.robot_xy)
        ):
            raise ValueError(f"scene {k}: shelf size or robot point differs from the model's")
        if np.max(sc.radius) > s.max_radius_m + 1e-12 or np.max(sc.height) > s.max_height_m + 1e-12:
            raise ValueError(
                f"scene {k}: objects larger than the model's bounds (radius <= {s.max_radius_m}, "
                f"height <= {s.max_height_m} m): build it with larger SimSettings.max_radius_m / "
                "max_height_m"
            )
        _check_picks(pk, n, k)
        rows.append(_one(sm, data, sc, list(pk)))
    b = len(rows)
    kmax = max(len(r["t"]) for r in rows)
    pmax = max(1, max(len(r["pick_obj"]) for r in rows))
    knot_t = np.full((b, kmax), np.inf)
    knot_q = np.zeros((b, kmax, 6))
    pick_start = np.full((b, pmax), NEVER, np.int32)
    pick_obj = np.full((b, pmax), -1, np.int32)
    for i, r in enumerate(rows):
        m = len(r["t"])
        knot_t[i, :m], knot_q[i, :m], knot_q[i, m:] = r["t"], r["q"], r["q"][-1]
        pick_start[i, : len(r["pick_obj"])] = r["pick_start"]
        pick_obj[i, : len(r["pick_obj"])] = r["pick_obj"]
    eq = np.stack([r["eq_data"] for r in rows])
    return Schedule(
        knot_t=knot_t,
        knot_q=knot_q,
        grip_on=np.stack([r["grip_on"] for r in rows]),
        release=np.stack([r["release"] for r in rows]),
        pick_start=pick_start,
        pick_obj=pick_obj,
        n_steps=np.array([int(np.ceil(r["t"][-1] / dt)) + 1 for r in rows], np.int32),
        qpos0=np.stack([r["qpos0"] for r in rows]),
        xyz0=np.stack([r["xyz0"] for r in rows]),
        drop_xyz=np.stack([r["drop_xyz"] for r in rows]),
        fields=scene_fields(
            sm,
            np.stack([np.asarray(sc.radius, float) for sc in scenes]),
            np.stack([np.asarray(sc.height, float) for sc in scenes]),
            eq,
        ),
        target=np.array([int(sc.target) for sc in scenes], np.int32),
        planned_success=(
            np.zeros(b, bool) if planned_success is None else np.asarray(planned_success, bool)
        ),
    )


def _one(sm: SimModel, data: mujoco.MjData, scene, picks: list[Pick]) -> dict:
    s, m, n = sm.settings, sm.model, sm.n_objects
    dt = s.timestep_s
    xy, height = np.asarray(scene.xy, float), np.asarray(scene.height, float)
    q_start = picks[0].segments[0][2][0] if picks else _rest_q(sm)
    qpos0 = initial_qpos(sm, q_start, xy, height)
    xyz0 = np.column_stack([xy, height / 2])
    eq_data = m.eq_data.copy()
    grip_on = np.full(n, NEVER, np.int32)
    release = np.full(n, NEVER, np.int32)
    drop_xyz = np.full((n, 3), np.nan)

    def fk(q):
        data.qpos[:] = qpos0
        data.qpos[sm.arm_qpos_adr] = q
        mujoco.mj_kinematics(m, data)
        return data.site_xpos[sm.site].copy()

    ts, qs = [0.0, s.settle_s], [q_start, q_start]

    def go(path, slow):
        p_prev = fk(qs[-1])
        for q in path:
            dq = float(np.max(np.abs(q - qs[-1])))
            p = fk(q)
            dur = dq / s.max_joint_speed_rad_s
            if slow:
                dur = max(dur, float(np.linalg.norm(p - p_prev)) / s.max_hand_speed_m_s)
            if dur > 0:
                ts.append(ts[-1] + dur)
                qs.append(np.asarray(q, float))
            p_prev = p

    def dwell():
        ts.append(ts[-1] + s.grasp_dwell_s)
        qs.append(qs[-1])
        return int(np.ceil(ts[-1] / dt))

    pick_start, pick_obj = [], []
    for pi, pk in enumerate(picks):
        pick_start.append(int(np.ceil(ts[-1] / dt)))
        pick_obj.append(pk.obj)
        held_before = None
        for name, held, path in pk.segments:
            if held is not None and held_before is None:  # the grasp: weld on
                grip_on[pk.obj] = dwell()
                # relative pose of the object in the hand at the planned grasp configuration
                data.qpos[:] = qpos0
                data.qpos[sm.arm_qpos_adr] = qs[-1]
                mujoco.mj_kinematics(m, data)
                ph, qh = _pose(data, sm.hand_body)
                p_rel, q_rel = _rel(ph, qh, xyz0[pk.obj], np.array([1.0, 0, 0, 0]))
                e = sm.grip_eq[pk.obj]
                eq_data[e, 3:6], eq_data[e, 6:10] = p_rel, q_rel
            if held is None and held_before is not None:  # the drop: weld off, park on
                release[pk.obj] = dwell()
                _set_park(sm, data, qpos0, qs[-1], eq_data, pk.obj, pi, drop_xyz)
            go(path[1:] if len(path) > 1 else path[:0], name in s.slow_segments)
            held_before = held
        if held_before is not None:  # ends holding the object: release at the end
            release[pk.obj] = dwell()
            _set_park(sm, data, qpos0, qs[-1], eq_data, pk.obj, pi, drop_xyz)
    ts.append(ts[-1] + s.settle_s)
    qs.append(qs[-1])
    return {
        "t": np.array(ts),
        "q": np.array(qs),
        "grip_on": grip_on,
        "release": release,
        "pick_start": pick_start,
        "pick_obj": pick_obj,
        "qpos0": qpos0,
        "xyz0": xyz0,
        "drop_xyz": drop_xyz,
        "eq_data": eq_data,
    }


def _set_park(sm, data, qpos0, q_drop, eq_data, obj, pick_index, drop_xyz) -> None:
    """Park weld of `obj`: out along the hand's approach axis from the planned drop."""
    m = sm.model
    data.qpos[:] = qpos0
    data.qpos[sm.arm_qpos_adr] = q_drop
    mujoco.mj_kinematics(m, data)
    ph, qh = _pose(data, sm.hand_body)
    e = sm.grip_eq[obj]
    p_obj = np.zeros(3)
    mujoco.mju_rotVecQuat(p_obj, eq_data[e, 3:6], qh)
    p_obj += ph
    q_obj = np.zeros(4)
    mujoco.mju_mulQuat(q_obj, qh, eq_data[e, 6:10])
    drop_xyz[obj] = p_obj
    approach = data.xmat[sm.hand_body].reshape(3, 3)[:, 2].copy()
    approach[2] = 0.0
    approach /= max(np.linalg.norm(approach), 1e-9)
    park = p_obj + approach * (sm.settings.park_distance_m - 0.15 * pick_index)
    park[2] = p_obj[2] + 0.5  # through the air: the way out touches nothing
    e = sm.park_eq[obj]
    eq_data[e, 3:6], eq_data[e, 6:10] = park, q_obj


def _rest_q(sm: SimModel) -> np.ndarray:
    """A still arm for a scene without picks: the model's reference configuration."""
    return sm.model.qpos0[sm.arm_qpos_adr].copy()
