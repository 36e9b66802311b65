"""GRASP: run the planned approach, close and lift on the arm and gripper."""

from __future__ import annotations

from cell.supervisor.context import Context
from cell.supervisor.fsm import Outcome


def run(ctx: Context) -> Outcome:
    result = ctx.stages.execute(ctx.plan, ctx)
    ctx.execution = result
    for name, traj in (result.trajectories or {}).items():
        ctx.log.executed(ctx, traj, name=name)
    if ctx.record is not None:
        ctx.record.extra["execution"] = {
            "completed": result.completed,
            "reason": result.reason,
            "gripper_width": None if result.gripper is None else float(result.gripper.width),
            "object_detected": None if result.gripper is None else bool(result.gripper.object_detected),
        }
    if not result.completed:
        ctx.reason = f"grasp motion did not complete: {result.reason or 'no reason given'}"
        return Outcome.EXECUTION_FAILED
    ctx.reason = "approached, closed and lifted"
    return Outcome.OK
