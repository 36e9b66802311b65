"""Back home after a failed grasp: a collision-free joint motion planned against the last perceived
scene, checked by the arm before it moves like every other motion.

When no path can be planned (the start may touch the observed cloud, e.g. after a contact or a
protective stop in the pile), the arm first retraces the way it came — the stages it executed in
this attempt, reversed: configurations the planner checked — and plans home from where that ends.
Only when that fails too may a backend's ``unplanned_home`` move run (the simulator offers one:
nothing there can be damaged); without one the retreat fails and the supervisor ends the round in
FAULT with the arm stopped and the log kept.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cell.execution.approach import retrace_path
from cell.execution.contact import ContactPolicy
from cell.planning.grasp_motion import arm_limits_from_specs, plan_joint_motion
from cell.planning.paths import PathError
from cell.planning.scene import PlanningScene
from cell.planning.timing import Limits, TimingError, time_path
from robots.hal import Arm
from robots.types import ArmSpecs, ExecutionResult, FloatArray, JointTrajectory

# (current joints, home joints, the arm's specs) -> a trajectory that was not collision-checked
UnplannedMove = Callable[[FloatArray, FloatArray, ArmSpecs], JointTrajectory]

AT_HOME = 1e-3  # rad


@dataclass
class Retreat:
    result: ExecutionResult
    trajectory: JointTrajectory | None = None  # what was executed (None when already home)
    fallback: str | None = None  # why the planned path was not used (the unplanned move ran instead)


def retreat_home(
    arm: Arm,
    scene: PlanningScene,
    home: FloatArray,
    cfg: object,
    *,
    contact: ContactPolicy,
    unplanned_home: UnplannedMove | None = None,
    came_by: list[JointTrajectory] | None = None,
) -> Retreat:
    """Home from wherever the arm is; ``came_by``: the arm stages it executed this attempt, in order."""
    home = np.asarray(home, dtype=float)
    q = arm.joint_positions()
    if float(np.max(np.abs(q - home))) < AT_HOME:
        contact.target_contact(False)
        return Retreat(ExecutionResult(True, 0.0, q, 0.0))
    limits = arm_limits_from_specs(arm.specs)
    try:
        traj = plan_joint_motion(scene, q, home, cfg, limits=limits)
    except (PathError, TimingError) as exc:
        first = f"{type(exc).__name__}: {exc}"
        back = retrace(arm, came_by or [], float(cfg.planning.approach_speed_scale))  # type: ignore[attr-defined]
        if isinstance(back, JointTrajectory) and arm.execute(back).completed:
            rest = retreat_home(arm, scene, home, cfg, contact=contact, unplanned_home=unplanned_home)
            note = f"{first}; retraced the way it came" + (f"; then {rest.fallback}" if rest.fallback else "")
            return Retreat(rest.result, back if rest.trajectory is None else rest.trajectory, note)
        if unplanned_home is None:
            why = back if isinstance(back, str) else "the way back stopped"
            return Retreat(ExecutionResult(False, 0.0, q, 0.0, stop_reason=f"no checked path home: {first}; {why}"))
        traj = unplanned_home(q, home, arm.specs)
        result = arm.execute(traj)
        contact.target_contact(False)
        return Retreat(result, traj, first)
    result = arm.execute(traj)
    contact.target_contact(False)
    return Retreat(result, traj, None)


def retrace(arm: Arm, came_by: list[JointTrajectory], speed_scale: float, near: float = 0.05) -> JointTrajectory | str:
    """The way the arm came, reversed, from the executed sample nearest to where it is (within
    ``near`` rad) back to where the attempt began, timed at ``speed_scale`` of its limits; or why
    not. Its waypoints are spaced as the back-off's (``approach.retrace_path``): a stop a hair past
    a sample, or a stage's last sample repeated as the next one's first, gave a path TOPP-RA could
    not time, read as "not on the way it came" (2 of 3 stops along a lift)."""
    if not came_by:
        return "no motion of this attempt to retrace"
    path = np.vstack([t.positions for t in came_by])
    q = np.asarray(arm.joint_positions(), float)
    gap = np.max(np.abs(path - q), axis=1)
    k = int(np.argmin(gap))
    if not (gap[k] <= near):
        return f"the arm is not on the way it came ({gap[k]:.3f} rad from it)"
    back = retrace_path(q, path, k, points=40)
    rate = 1.0 / float(came_by[0].times[1] - came_by[0].times[0])
    if len(back) < 2:  # already where the attempt began: stand still there
        still = np.vstack([q, q])
        return JointTrajectory(np.array([0.0, 1.0 / rate]), still, np.zeros_like(still), np.zeros_like(still),
                               came_by[0].joint_names)  # fmt: skip
    specs = arm.specs
    lim = Limits.of(specs, speed_scale, rate)
    try:
        return time_path(back, lim, smooth=False, joint_names=came_by[0].joint_names)
    except TimingError as exc:
        return f"the way back could not be timed: {exc}"
