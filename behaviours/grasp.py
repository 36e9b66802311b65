"""GRASP: run the planned approach, close and lift on the arm and gripper."""

from __future__ import annotations

from cell.supervisor.context import Context
from cell.supervisor.records import GraspExecution
from cell.supervisor.states import Outcome


def _log_executed(ctx: Context, execution: GraspExecution | None) -> None:
    if execution is not None:
        for name, traj in execution.trajectories.items():
            ctx.log.executed(ctx, traj, name=name)


def run(ctx: Context) -> Outcome:
    try:
        result = ctx.stages.execute(ctx.plan, ctx)
    except BaseException:
        _log_executed(ctx, ctx.execution)  # a stage raised: the stages left what ran in ctx.execution
        raise
    ctx.execution = result
    _log_executed(ctx, result)
    if ctx.record is not None:
        ctx.record.extra["execution"] = {
            "completed": result.completed,
            "reason": result.reason,
            "gripper_width": None if result.gripper is None else float(result.gripper.width),
            "object_detected": None if result.gripper is None else bool(result.gripper.object_detected),
        }
        if result.contact is not None:
            c = result.contact
            ctx.record.extra["approach_contact"] = {
                "fraction": round(c.fraction, 4),
                "force_n": round(c.force, 2),
                "where": c.where,
                "closed_early_m": None if result.closed_early is None else round(result.closed_early, 4),
                "backed_off": result.backed_off,
            }
    if result.backed_off:
        ctx.reason = f"guarded approach: {result.reason}"
        return Outcome.CONTACT
    if not result.completed:
        ctx.reason = f"grasp motion did not complete: {result.reason or 'no reason given'}"
        return Outcome.EXECUTION_FAILED
    ctx.reason = "approached, closed and lifted"
    return Outcome.OK
