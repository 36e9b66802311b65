"""VERIFY: is the object held? Robot-side signals only (jaw width, the gripper's own detection,
and the width again after a hold, which catches a slipping object): never the simulator's truth."""

from __future__ import annotations

from cell.supervisor.context import Context
from cell.supervisor.fsm import Outcome


def run(ctx: Context) -> Outcome:
    sup = ctx.config.supervisor
    gripper = ctx.hw.gripper
    closed = gripper.specs.min_width
    w0 = float(gripper.width())
    ctx.hw.clock.sleep(sup.verify_hold_s)
    w1 = float(gripper.width())
    ex = ctx.execution
    detected = None if ex is None or ex.gripper is None else bool(ex.gripper.object_detected)
    ctx.verify = {"width_before": w0, "width_after": w1, "object_detected": detected}
    if ctx.record is not None:
        ctx.record.extra["verify"] = dict(ctx.verify)
    if w1 <= closed + sup.verify_min_width:
        ctx.reason = f"jaws closed to {w1 * 1000:.1f} mm: nothing between the fingers"
        return Outcome.MISSED
    if abs(w1 - w0) > sup.verify_max_slip:
        ctx.reason = f"width changed {abs(w1 - w0) * 1000:.1f} mm during a {sup.verify_hold_s} s hold: slipping"
        return Outcome.MISSED
    if detected is False:
        ctx.reason = "the gripper reports no object"
        return Outcome.MISSED
    ctx.reason = f"holding at {w1 * 1000:.1f} mm"
    return Outcome.HOLDING
