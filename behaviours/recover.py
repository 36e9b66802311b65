"""RECOVER: open the gripper, retreat and go home, ready to perceive again."""

from __future__ import annotations

from cell.supervisor.context import Context
from cell.supervisor.states import Outcome


def run(ctx: Context) -> Outcome:
    limit = ctx.config.supervisor.max_recovers
    if ctx.recover_count >= limit:  # counts earlier RECOVERs of this round
        ctx.reason = f"already recovered {ctx.recover_count} times this round (max {limit})"
        return Outcome.GIVE_UP
    ctx.hw.gripper.open()
    result = ctx.stages.retreat_home(ctx)
    if not result.completed:
        ctx.reason = f"could not go home: {result.stop_reason}"
        return Outcome.GIVE_UP
    ctx.reason = "gripper open, arm home"
    return Outcome.OK
