"""UNLOCK: after a protective stop, wait what the controller requires, then release it (the
operator's 'unlock'); RECOVER retreats along a checked path next. Too many in a round, an arm that
cannot unlock, or an emergency stop (only a person may release that) end the round in FAULT."""

from __future__ import annotations

from cell.supervisor.context import Context
from cell.supervisor.states import Outcome
from robots.types import SafetyState


def run(ctx: Context) -> Outcome:
    arm, limit = ctx.hw.arm, ctx.config.supervisor.max_unlocks
    if ctx.unlock_count >= limit:  # counts earlier UNLOCKs of this round
        ctx.reason = f"already unlocked {ctx.unlock_count} protective stops this round (max {limit})"
        return Outcome.GIVE_UP
    if arm.safety_state() is SafetyState.EMERGENCY_STOP:
        ctx.reason = "emergency stop: only a person may release it"
        return Outcome.GIVE_UP
    wait = arm.specs.unlock_wait_s
    if wait is None:
        ctx.reason = "this arm cannot unlock a protective stop"
        return Outcome.GIVE_UP
    ctx.hw.clock.sleep(wait)
    arm.unlock_protective_stop()
    if arm.safety_state() is not SafetyState.NORMAL:
        ctx.reason = f"still {arm.safety_state().value} after the unlock"
        return Outcome.GIVE_UP
    ctx.reason = f"protective stop unlocked after {wait:.1f} s"
    return Outcome.OK
