"""VERIFY: is the object held? Robot-side signals only (jaw width, the gripper's own detection,
and the width again after a hold, which catches a slipping object): never the simulator's truth.

Uses ``ctx.stages.verify`` (the planner's ``verify_hold``) when the stages have it, else the same
checks here with the supervisor's thresholds."""

from __future__ import annotations

from typing import Any

from cell.supervisor.context import Context
from cell.supervisor.fsm import Outcome


def _own_checks(ctx: Context) -> dict[str, Any]:
    sup = ctx.config.supervisor
    gripper = ctx.hw.gripper
    closed = gripper.specs.min_width
    w0 = float(gripper.width())
    ctx.hw.clock.sleep(sup.verify_hold_s)
    w1 = float(gripper.width())
    ex = ctx.execution
    detected = None if ex is None or ex.gripper is None else bool(ex.gripper.object_detected)
    out: dict[str, Any] = {"width": w0, "width_after_hold": w1, "object_detected": detected}
    if w1 <= closed + sup.verify_min_width:
        out.update(holding=False, reason=f"jaws closed to {w1 * 1000:.1f} mm: nothing between the fingers")
    elif abs(w1 - w0) > sup.verify_max_slip:
        out.update(holding=False, reason=f"width changed {abs(w1 - w0) * 1000:.1f} mm during the hold: slipping")
    elif detected is False:
        out.update(holding=False, reason="the gripper reports no object")
    else:
        out.update(holding=True, reason=f"holding at {w1 * 1000:.1f} mm")
    return out


def run(ctx: Context) -> Outcome:
    check = getattr(ctx.stages, "verify", None)
    result = check(ctx) if check is not None else _own_checks(ctx)
    ctx.verify = dict(result)
    if ctx.record is not None:
        ctx.record.extra["verify"] = dict(result)
    ctx.reason = str(result.get("reason", ""))
    return Outcome.HOLDING if result["holding"] else Outcome.MISSED
