"""Back home after a failed grasp: a collision-free joint motion planned against the last perceived
scene, checked by the arm before it moves like every other motion.

When no path can be planned (the start may touch the observed cloud), a backend may offer an
``unplanned_home`` move (the simulator does: nothing there can be damaged); without one the retreat
fails and the supervisor ends the round in FAULT with the arm stopped and the log kept.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cell.execution.contact import ContactPolicy
from cell.planning.grasp_motion import arm_limits_from_specs, plan_joint_motion
from cell.planning.paths import PathError
from cell.planning.scene import PlanningScene
from cell.planning.timing import TimingError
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
) -> Retreat:
    home = np.asarray(home, dtype=float)
    q = arm.joint_positions()
    if float(np.max(np.abs(q - home))) < AT_HOME:
        contact.target_contact(False)
        return Retreat(ExecutionResult(True, 0.0, q, 0.0))
    fallback = None
    try:
        traj = plan_joint_motion(scene, q, home, cfg, limits=arm_limits_from_specs(arm.specs))
    except (PathError, TimingError) as exc:
        if unplanned_home is None:
            return Retreat(ExecutionResult(False, 0.0, q, 0.0, stop_reason=f"no checked path home: {exc}"))
        fallback = f"{type(exc).__name__}: {exc}"
        traj = unplanned_home(q, home, arm.specs)
    result = arm.execute(traj)
    contact.target_contact(False)
    return Retreat(result, traj, fallback)
