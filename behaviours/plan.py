"""PLAN: a motion for the next-best candidate; an infeasible one hands over to the next."""

from __future__ import annotations

from cell.supervisor.context import Context
from cell.supervisor.records import grasp_summary
from cell.supervisor.states import Outcome


def run(ctx: Context) -> Outcome:
    limit = min(len(ctx.order), ctx.config.supervisor.max_plan_candidates)
    if ctx.cursor >= limit:
        ctx.reason = f"none of the {ctx.cursor} best candidates could be planned"
        if ctx.record is not None:
            ctx.record.planning_outcome = "exhausted"
            ctx.record.extra["plan_rejections"] = list(ctx.plan_rejections)
        return Outcome.CANDIDATES_EXHAUSTED
    index = ctx.order[ctx.cursor]
    rank = ctx.cursor
    ctx.cursor += 1
    grasp = ctx.candidates[index]
    result = ctx.stages.plan(grasp, ctx)
    if not result.ok:
        ctx.plan_rejections.append(f"#{rank}: {result.reason}")
        ctx.reason = f"candidate rank {rank} (score {grasp.score:.3f}): {result.reason}"
        return Outcome.PLAN_FAILED
    ctx.chosen, ctx.chosen_index, ctx.plan = grasp, index, result.plan
    ctx.log.chosen(ctx, grasp)
    if result.trajectory is not None:
        ctx.log.planned_path(ctx, result.trajectory)
    if ctx.record is not None:
        opening = {} if result.opening is None else {"opening": result.opening}
        ctx.record.grasp = grasp_summary(grasp, rank=rank, index=index, **opening)
        ctx.record.planning_outcome = "ok" if rank == 0 else f"ok after {rank} rejected"
        ctx.record.extra["plan_rejections"] = list(ctx.plan_rejections)
        if result.drop is not None:
            ctx.record.extra["drop"] = result.drop
    ctx.reason = f"candidate rank {rank} (score {grasp.score:.3f}) planned"
    return Outcome.OK
