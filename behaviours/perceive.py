"""PERCEIVE: capture a frame, segment the objects from the table; an empty area ends the round.

"Empty" is confirmed by ``supervisor.area_clear_looks`` frames in a row: one frame whose depth
missed the objects (dark, shiny or transparent ones, an exposure change) ended a round, and on a
cell with no reset the run, with every object still on the table."""

from __future__ import annotations

from typing import TYPE_CHECKING

from cell.supervisor.context import Context
from cell.supervisor.states import Outcome

if TYPE_CHECKING:
    from cell.perception.pipeline import PerceptionResult


def _look(ctx: Context) -> PerceptionResult:
    frame = ctx.hw.camera.capture()
    ctx.frame = frame
    ctx.log.frame(ctx, frame)
    ctx.log.joint_state(ctx, ctx.hw.arm.joint_positions(), ctx.hw.gripper.width())
    result = ctx.stages.perceive(frame)
    ctx.perception = result
    if len(result.cloud):
        ctx.log.cloud(ctx, result.cloud)
    return result


def _clear(ctx: Context, result: PerceptionResult) -> bool:
    n, threshold = len(result.cloud), ctx.config.supervisor.area_clear_points
    return n < threshold and (result.ok or result.plane is not None)


def run(ctx: Context) -> Outcome:
    result = _look(ctx)
    looks, seen = ctx.config.supervisor.area_clear_looks, []
    while _clear(ctx, result):
        seen.append(len(result.cloud))
        if len(seen) >= looks:
            threshold = ctx.config.supervisor.area_clear_points
            frames = "" if looks == 1 else f" in {looks} frames ({', '.join(map(str, seen))})"
            ctx.reason = f"{seen[-1]} object points above the table (< {threshold}){frames}"
            return Outcome.AREA_CLEAR
        result = _look(ctx)  # the arm is home: one more frame costs a capture
    n = len(result.cloud)
    if not result.ok:
        ctx.reason = f"perception failed: {result.reason or 'no reason given'}"
        return Outcome.PERCEPTION_FAILED
    ctx.reason = f"{n} object points" + (f" (a frame before saw {seen[0]})" if seen else "")
    if ctx.record is not None:
        ctx.record.extra["cloud_points"] = n
    return Outcome.OK
