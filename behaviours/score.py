"""SCORE: quality of every candidate; keeps those above ``min_score``, best first."""

from __future__ import annotations

import numpy as np

from cell.supervisor.context import Context
from cell.supervisor.states import Outcome


def run(ctx: Context) -> Outcome:
    cloud = None if ctx.perception is None else ctx.perception.cloud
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
    order = [int(i) for i in keep[np.argsort(-scores[keep], kind="stable")]]
    demoted = 0
    sup = ctx.config.supervisor
    if sup.avoid_failed_grasps and ctx.failed_grasps and order:
        # The scene often looks the same after a miss, so the same grasp would win again: the
        # robot remembers where it failed and tries those last.
        like = like_failed(
            [ctx.candidates[i].T_world_grasp for i in order],
            ctx.failed_grasps,
            sup.failed_grasp_radius,
            np.deg2rad(sup.failed_grasp_angle_deg),
        )
        order = [i for i, b in zip(order, like, strict=True) if not b] + [
            i for i, b in zip(order, like, strict=True) if b
        ]
        demoted = int(like.sum())
    ctx.order = order
    ctx.cursor = 0
    if not ctx.order:
        ctx.reason = f"no candidate scores >= {sup.min_score} (best {scores.max():.3f})"
        return Outcome.NO_CANDIDATE
    ctx.reason = f"{len(ctx.order)} candidates kept, best score {scores[ctx.order[0]]:.3f}"
    if demoted:
        ctx.reason += f"; {demoted} like an earlier failed grasp ranked last"
    if ctx.record is not None:
        ctx.record.extra["demoted_like_failed"] = demoted
    return Outcome.OK


def like_failed(poses: list[np.ndarray], failed: list[np.ndarray], radius: float, angle: float) -> np.ndarray:
    """For each grasp pose: is it within ``radius`` of a failed grasp and approaching within
    ``angle`` (rad) of it? Approach is the grasp frame's x axis."""
    P = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    F = np.asarray(failed, dtype=float).reshape(-1, 4, 4)
    dist = np.linalg.norm(P[:, None, :3, 3] - F[None, :, :3, 3], axis=-1)
    cos = np.einsum("ik,jk->ij", P[:, :3, 0], F[:, :3, 0])
    return np.any((dist < radius) & (cos > np.cos(angle)), axis=1)
