"""The carry of an object still held when an attempt went wrong (RECOVER): from wherever the arm
stopped to the drop pose above the bin, with the object attached as it hangs in the hand now.

A recovery that opened the jaws first dropped a lifted object from where the arm stood: onto the
pile, the table's edge or the floor. Carried, it goes where a delivered object goes; the rest of
the recovery (home) starts from the drop pose."""

from __future__ import annotations

import numpy as np

from cell.planning.grasp_motion import (
    ArmLimits,
    GraspPlan,
    _Fail,
    _time,
    _transit_path,
    arm_limits_from_config,
    drop_height,
    held_points,
    in_tcp_frame,
)
from cell.planning.paths import PathOptions
from cell.planning.scene import Box, PlanningScene
from robots.types import FloatArray, JointTrajectory


def plan_carry(
    plan: GraspPlan, q_now: FloatArray, scene: PlanningScene, cfg: object, *, limits: ArmLimits | None = None
) -> JointTrajectory | str:
    """A checked, timed transit from ``q_now`` to the drop pose above the bin, planned with the
    grasped object's box attached where the hand now carries it (its pose in the hand as at the
    close: ``plan.T_world_tcp``), at the carry speed; or why there is none. The scene is left as
    it was."""
    kin, pcfg = scene.kin, cfg.planning  # type: ignore[attr-defined]
    lim = limits or arm_limits_from_config(kin, cfg)
    opts = PathOptions(pcfg.edge_resolution, pcfg.planner_timeout, seed=pcfg.planner_seed, planner=pcfg.planner)
    q_now = np.asarray(q_now, float)
    T_grasp, T_now = np.asarray(plan.T_world_tcp, float), kin.fk(q_now)
    held = held_points(scene, plan.target_points)  # where they were seen, before attaching takes them out
    held_tcp = in_tcp_frame(held, T_grasp)
    reach = float(np.max(np.linalg.norm(held_tcp, axis=1))) if len(held_tcp) else None
    state = scene.snapshot()
    try:
        if plan.object_box is not None:
            moved = T_now @ np.linalg.inv(T_grasp) @ plan.object_box.T_world  # it moved with the hand
            scene.attach_object(T_now, box=Box(moved, plan.object_box.size))
        path, _, _ = _transit_path(q_now, scene, kin, cfg, opts, drop_height(cfg, reach), held_tcp)
        return _time("transit", path, lim, False, pcfg, pcfg.carry_speed_scale)
    except _Fail as f:
        return f"{f.reason} ({f.detail})"
    finally:
        scene.restore(state)
