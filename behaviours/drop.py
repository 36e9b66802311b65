"""DROP: carry the held object to the bin, release it and go home. Losing it on the way is a failed
attempt (RECOVER goes home, PERCEIVE looks where it fell), not a fault."""

from __future__ import annotations

import math

from cell.supervisor.context import Context
from cell.supervisor.states import Outcome
from robots.errors import SensorError


def run(ctx: Context) -> Outcome:
    closed_margin = ctx.config.planning.verify_closed_margin  # VERIFY's 'closed on nothing'
    gripper = ctx.hw.gripper
    moved = ctx.stages.move_to_drop(ctx)
    width = float(gripper.width())
    if not math.isfinite(width):  # neither held nor lost: the reading says nothing, so stop
        raise SensorError(f"the gripper's jaw width reads {width} on the way to the bin")
    if width <= gripper.specs.min_width + closed_margin:
        ctx.reason = f"jaws at {width * 1000:.1f} mm on the way to the bin: object lost"
        return Outcome.OBJECT_LOST
    if not moved.completed:
        ctx.reason = f"move to the bin stopped: {moved.stop_reason}"
        return Outcome.EXECUTION_FAILED
    home = ctx.stages.release_and_home(ctx)
    if not home.completed:
        ctx.reason = f"released over the bin, but the move home stopped: {home.stop_reason}"
        return Outcome.EXECUTION_FAILED
    ctx.reason = "released over the bin and back home"
    return Outcome.OK
