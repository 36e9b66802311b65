"""SCORE: quality of every candidate; keeps those above ``min_score``, best first."""

from __future__ import annotations

import numpy as np

from cell.supervisor.context import Context
from cell.supervisor.fsm import Outcome


def run(ctx: Context) -> Outcome:
    cloud = getattr(ctx.perception, "cloud", None)
    scores = np.asarray(ctx.stages.score(ctx.candidates, cloud), dtype=float).reshape(-1)
    if scores.shape[0] != len(ctx.candidates):
        raise ValueError(f"scorer returned {scores.shape[0]} scores for {len(ctx.candidates)} candidates")
    if not np.all(np.isfinite(scores)):
        raise ValueError("scorer returned non-finite scores")
    for g, s in zip(ctx.candidates, scores, strict=True):
        g.score = float(s)
    ctx.scores = scores
    ctx.log.candidates(ctx, ctx.candidates, scores)
    keep = np.flatnonzero(scores >= ctx.config.supervisor.min_score)
    # best first; ties keep sampling order so that a run is deterministic
    ctx.order = [int(i) for i in keep[np.argsort(-scores[keep], kind="stable")]]
    ctx.cursor = 0
    if not ctx.order:
        ctx.reason = f"no candidate scores >= {ctx.config.supervisor.min_score} (best {scores.max():.3f})"
        return Outcome.NO_CANDIDATE
    ctx.reason = f"{len(ctx.order)} candidates kept, best score {scores[ctx.order[0]]:.3f}"
    return Outcome.OK
