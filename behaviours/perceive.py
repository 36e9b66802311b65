"""PERCEIVE: capture a frame, segment the objects from the table; an empty area ends the round."""

from __future__ import annotations

from cell.supervisor.context import Context
from cell.supervisor.states import Outcome


def run(ctx: Context) -> Outcome:
    frame = ctx.hw.camera.capture()
    ctx.frame = frame
    ctx.log.frame(ctx, frame)
    ctx.log.joint_state(ctx, ctx.hw.arm.joint_positions(), ctx.hw.gripper.width())
    result = ctx.stages.perceive(frame)
    ctx.perception = result
    cloud = result.cloud
    n = len(cloud)
    if n:
        ctx.log.cloud(ctx, cloud)
    threshold = ctx.config.supervisor.area_clear_points
    found_table = result.plane is not None
    if result.ok and n < threshold or not result.ok and found_table and n < threshold:
        ctx.reason = f"{n} object points above the table (< {threshold})"
        return Outcome.AREA_CLEAR
    if not result.ok:
        ctx.reason = f"perception failed: {result.reason or 'no reason given'}"
        return Outcome.PERCEPTION_FAILED
    ctx.reason = f"{n} object points"
    if ctx.record is not None:
        ctx.record.extra["cloud_points"] = n
    return Outcome.OK
