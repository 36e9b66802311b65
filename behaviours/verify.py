"""VERIFY: is the object held? Robot-side signals only (jaw width, the gripper's own detection,
and the width again after a hold, which catches a slipping object): never the simulator's truth.
The check is ``ctx.stages.verify`` (``cell.execution.verify.verify_hold`` in the real stages)."""

from __future__ import annotations

from cell.supervisor.context import Context
from cell.supervisor.states import Outcome


def run(ctx: Context) -> Outcome:
    result = ctx.stages.verify(ctx)
    ctx.verify = dict(result)
    if ctx.record is not None:
        ctx.record.extra["verify"] = dict(result)
    ctx.reason = str(result.get("reason", ""))
    return Outcome.HOLDING if result["holding"] else Outcome.MISSED
