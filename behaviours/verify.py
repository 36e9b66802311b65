"""VERIFY: is the object held? Robot-side signals only (jaw width, the gripper's own detection,
and the width again after a hold, which catches a slipping object): never the simulator's truth.

Uses ``ctx.stages.verify`` when the stages have one, else the planner's ``verify_hold`` (the one
implementation, with the ``[planning]`` verify thresholds)."""

from __future__ import annotations

from typing import Any

from cell.planning.verify import verify_hold
from cell.supervisor.context import Context
from cell.supervisor.fsm import Outcome


def _verify_hold(ctx: Context) -> dict[str, Any]:
    close = None if ctx.execution is None else ctx.execution.gripper
    return verify_hold(ctx.hw.gripper, ctx.hw.clock, close, ctx.config.planning).as_dict()


def run(ctx: Context) -> Outcome:
    check = getattr(ctx.stages, "verify", None)
    result = check(ctx) if check is not None else _verify_hold(ctx)
    ctx.verify = dict(result)
    if ctx.record is not None:
        ctx.record.extra["verify"] = dict(result)
    ctx.reason = str(result.get("reason", ""))
    return Outcome.HOLDING if result["holding"] else Outcome.MISSED
