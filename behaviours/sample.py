"""SAMPLE: grasp candidates on the perceived cloud (GPG); none ends the round."""

from __future__ import annotations

from cell.supervisor.context import Context
from cell.supervisor.states import Outcome


def run(ctx: Context) -> Outcome:
    grasps = list(ctx.stages.sample(ctx.perception, ctx.rng))
    ctx.candidates = grasps
    if ctx.record is not None:
        ctx.record.extra["candidates"] = len(grasps)
    if not grasps:
        ctx.reason = "the sampler found no collision-free candidate"
        return Outcome.NO_CANDIDATE
    ctx.reason = f"{len(grasps)} candidates"
    return Outcome.OK
