"""What RECOVER does with an object still in the jaws: let it go only where it is meant to be.

A recovery that opened the jaws where the arm stood dropped a lifted object onto the pile, the
table's edge or the floor (a review: a protective stop in transit, the object released 20 cm up).
Held now (the jaw width says so, robot-side), the object is carried to the bin on a planned,
checked transit (``cell.planning.carry``); if there is none, it is put back where it was taken,
the arm retracing its own lift and transit (the way the object just came, free then); if the arm
is not on that way either, nothing is released: the caller stops the arm for a person."""

from __future__ import annotations

from dataclasses import dataclass

from cell.execution.retreat import retrace
from cell.planning.carry import plan_carry
from cell.planning.grasp_motion import GraspPlan, arm_limits_from_specs
from cell.planning.scene import PlanningScene
from robots.hal import Arm, Gripper
from robots.types import ExecutionResult, JointTrajectory


@dataclass
class PutAway:
    result: ExecutionResult  # the last motion; completed: the object was let go where meant
    how: str  # "carried to the bin", "put back where it was taken", or why neither
    trajectory: JointTrajectory | None = None
    in_bin: bool = False  # released over the bin (carried there)


def put_away_held(arm: Arm, gripper: Gripper, scene: PlanningScene, plan: GraspPlan | None, cfg: object) -> PutAway:
    q = arm.joint_positions()
    why = "no grasp plan to carry it by"
    if isinstance(plan, GraspPlan):
        carry = plan_carry(plan, q, scene, cfg, limits=arm_limits_from_specs(arm.specs))
        if isinstance(carry, JointTrajectory):
            res = arm.execute(carry)
            if res.completed:
                gripper.open()
                return PutAway(res, "carried to the bin", carry, in_bin=True)
            why = f"the carry to the bin stopped: {res.stop_reason}"
        else:
            why = f"no carry to the bin: {carry}"
    came = [] if not isinstance(plan, GraspPlan) else _since_close(plan)
    back = retrace(arm, came, float(cfg.planning.approach_speed_scale))  # type: ignore[attr-defined]
    if isinstance(back, JointTrajectory):
        res = arm.execute(back)
        if res.completed:
            gripper.open()
            return PutAway(res, f"put back where it was taken ({why})", back)
        why += f"; the way back stopped: {res.stop_reason}"
    else:
        why += f"; {back}"
    return PutAway(ExecutionResult(False, 0.0, q, 0.0, stop_reason=why), why)


def _since_close(plan: GraspPlan) -> list[JointTrajectory]:
    """The motions planned after the close (lift, transit): the way the held object came."""
    names = [s.name for s in plan.stages]
    return [t for n in ("lift", "transit") if n in names and (t := plan.stage(n).trajectory) is not None]
