"""PERCEIVE: capture a frame, segment the objects from the table; an empty area ends the round.

"Empty" is confirmed by ``supervisor.area_clear_looks`` frames in a row: one frame whose depth
missed the objects (dark, shiny or transparent ones, an exposure change) ended a round, and on a
cell with no reset the run, with every object still on the table.

Only a frame of the scene as it is now is used: stamped, on the cell's clock, no earlier than when
PERCEIVE began (every motion before it had ended: the arm at rest, the last grasp's object gone)
and no later than the clock's now. A backend may hand back a buffered frame from before the last
motion; such a frame is asked for again up to ``FRESH_FRAME_TRIES`` times, and a camera that keeps
giving them ends the round in FAULT (``stale_frame``), the arm still: no plan on a scene that no
longer exists."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from cell.supervisor.context import Context
from cell.supervisor.states import Outcome
from robots.hal import frame_stamp_problem
from robots.types import CameraFrame

if TYPE_CHECKING:
    from cell.perception.pipeline import PerceptionResult

log = logging.getLogger(__name__)

FRESH_FRAME_TRIES = 3  # captures per look before a camera giving only old frames is a fault
FRESH_FRAME_WAIT_S = 0.05  # clock s between them: a buffered camera's next frame is there by then


class StaleCamera(Exception):
    """Every capture of one look was of an earlier scene (or not a time on the clock)."""


def _fresh_frame(ctx: Context, since: float, refused: list[str]) -> CameraFrame:
    """A frame stamped between ``since`` and now on the cell's clock, asking again for a stale one
    (each refusal appended to ``refused``)."""
    camera, clock = ctx.hw.camera, ctx.hw.clock
    for i in range(FRESH_FRAME_TRIES):
        if i:
            clock.sleep(FRESH_FRAME_WAIT_S)  # only ever after a refused frame: a run of fresh ones is unchanged
        frame = camera.capture()
        problem = frame_stamp_problem(frame.timestamp, since, clock.now())
        if not problem:
            return frame
        refused.append(problem)
        log.warning("PERCEIVE: camera %s: frame refused: %s", frame.camera_name, problem)
    raise StaleCamera(
        f"camera {frame.camera_name}: {FRESH_FRAME_TRIES} frames in a row not of the scene since PERCEIVE began "
        f"at {since:.6f} s on the cell's clock (last: {refused[-1]}); no plan on an old scene"
    )


def _look(ctx: Context, since: float, refused: list[str]) -> PerceptionResult:
    frame = _fresh_frame(ctx, since, refused)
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
    # the runner's start of this state; called on its own, now (nothing moves before the capture)
    since = ctx.state_started if ctx.state_started is not None else ctx.hw.clock.now()
    refused: list[str] = []
    try:
        outcome = _perceive(ctx, since, refused)
    except StaleCamera as exc:
        ctx.reason = str(exc)
        return Outcome.STALE_FRAME
    if refused:  # asked again and got a fresh one: say so on the transition
        ctx.reason += f" ({len(refused)} older frame(s) refused first: {refused[0]})"
    return outcome


def _perceive(ctx: Context, since: float, refused: list[str]) -> Outcome:
    result = _look(ctx, since, refused)
    looks, seen = ctx.config.supervisor.area_clear_looks, []
    while _clear(ctx, result):
        seen.append(len(result.cloud))
        if len(seen) >= looks:
            threshold = ctx.config.supervisor.area_clear_points
            frames = "" if looks == 1 else f" in {looks} frames ({', '.join(map(str, seen))})"
            ctx.reason = f"{seen[-1]} object points above the table (< {threshold}){frames}"
            return Outcome.AREA_CLEAR
        result = _look(ctx, since, refused)  # the arm is home: one more frame costs a capture
    n = len(result.cloud)
    if not result.ok:
        ctx.reason = f"perception failed: {result.reason or 'no reason given'}"
        return Outcome.PERCEPTION_FAILED
    ctx.reason = f"{n} object points" + (f" (a frame before saw {seen[0]})" if seen else "")
    if ctx.record is not None:
        ctx.record.extra["cloud_points"] = n
    return Outcome.OK
