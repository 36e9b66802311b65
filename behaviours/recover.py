"""RECOVER: let go of what the jaws hold where it is meant to be, open the gripper, retreat and go
home, ready to perceive again.

The jaw width says whether something is held (robot-side, as VERIFY reads it: near the open end,
the close's own object detection tells an object as wide as the stroke from jaws that never closed,
until the jaws have opened since). A cycle whose grasp stopped before its close holds nothing,
whatever the width: a pre-shaped opening (``planning.preshape_clearance``) lies between closed and
open, and taking it for an object carried empty jaws from a contact pose across the pile instead
of retracing the approach. Held, it is carried
to the bin or put back where it was taken before the jaws open (``cell.execution.held``); with
neither possible nothing is released: GIVE_UP stops the arm holding it, for a person."""

from __future__ import annotations

import math

from cell.execution.verify import classify_width
from cell.supervisor.context import Context
from cell.supervisor.states import Outcome
from robots.errors import SensorError


def run(ctx: Context) -> Outcome:
    limit = ctx.config.supervisor.max_recovers
    if ctx.recover_count >= limit:  # counts earlier RECOVERs of this round
        ctx.reason = f"already recovered {ctx.recover_count} times this round (max {limit})"
        return Outcome.GIVE_UP
    gripper, said = ctx.hw.gripper, ""
    width = float(gripper.width())
    if not math.isfinite(width):  # neither held nor empty: opening could drop something anywhere
        raise SensorError(f"the gripper's jaw width reads {width} before the recovery opens it")
    close = None if ctx.execution is None or ctx.jaws_opened else ctx.execution.gripper
    detected = None if close is None else bool(close.object_detected)
    specs = gripper.specs
    never_closed = ctx.execution is not None and "close" not in ctx.execution.sequence
    if never_closed:
        pass  # the retreat retraces the approach, as with open jaws
    elif classify_width(width, specs.min_width, specs.max_width, ctx.config.planning, detected) is None:
        away = ctx.stages.put_away_held(ctx)
        if not away.result.completed:
            ctx.reason = f"jaws at {width * 1000:.1f} mm: something held, and nowhere checked to let it go ({away.how})"
            return Outcome.GIVE_UP
        said = f"held at {width * 1000:.1f} mm: {away.how}; "
    gripper.open()
    ctx.jaws_opened = True
    result = ctx.stages.retreat_home(ctx)
    if not result.completed:
        ctx.reason = f"{said}could not go home: {result.stop_reason}"
        return Outcome.GIVE_UP
    ctx.reason = f"{said}gripper open, arm home"
    return Outcome.OK
