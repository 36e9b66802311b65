"""`cell bench decision`: frame in hand -> planned grasp (the simulator's render excluded), per
stage, today's path and the new one side by side in this process.

Attempts: simulated piles (seeds 100.., 5 and 3 objects: a full pile and one later in a round),
one camera frame each, rendered before anything is timed. Each attempt runs both paths in turn
(which goes first alternates), on the same frame and the same seeds, as the supervisor runs the
stages: PERCEIVE (``process_frame``), SAMPLE (GPG), SCORE (the shipped 2-class PointNetGPD), PLAN
(the planning scene of the frame, then ``plan_grasp`` down the ranking until one plans, at most
``supervisor.max_plan_candidates``). Today's path = the folded fp32 scorer on every crop point
of every candidate in one pass (``FoldedPointNet``), the hand search's numpy expression one sample
at a time (``gpg._push_numpy``, which the compiled batch matches bit for bit) and a planning scene
that rebuilds the observed octree for every approach. The new path = the shipped scorer (its
engine, two passes: ``scoring.cascade_points`` / ``cascade_keep``, its groups of crops on
``scoring.threads`` threads of one product each), the compiled hand search and the scene as it
is. Code both paths share (perception, the collision and crop queries, the planner, TOPP-RA's
sampling, the held object's components) is measured against an earlier version by running this
benchmark from that version's checkout: README, Speed. Each frame is decided ``repeats`` times
per path. Medians over attempts (wall clock); the ratio is today / new per
attempt, then the median.

Floors: scoring = the network's FLOPs on the distinct crop points the new scorer's engine ran
(both passes) at this process's measured matrix-product rate for the layer shape the engine runs
((2048 x 128) @ (128 x 1024)), fp32 and bf16; the other stages have no known floor.

Where ``scoring.precision = auto`` runs bf16 (a CPU with AMX / AVX512-BF16), a third path runs the
new path with the scorer in fp32 (``new fp32``), interleaved with the others on the same frames:
its ``fp32/bf16`` ratio and how often both precisions choose the same grasp are the bf16 gain and
its effect on decisions, measured in this process.
"""

from __future__ import annotations

import os
import statistics
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from cell.bench.score import matmul_rates, model_gflop

SEEDS = (100, 101, 102, 103)
OBJECTS = (5, 3)


@dataclass
class _Path:
    name: str
    scorer: Any
    scene_cls: type
    kernel: Any  # the hand search's compiled grid (None: today's numpy expression)
    stage_ms: dict[str, list[float]] = field(default_factory=dict)
    chosen: list[tuple[int, int]] = field(default_factory=list)  # (candidates, chosen index)
    flop: list[float] = field(default_factory=list)  # GFLOP of the network on the distinct crop points

    def add(self, key: str, seconds: float) -> None:
        self.stage_ms.setdefault(key, []).append(1e3 * seconds)


def _today_scene_cls() -> type:
    from cell.planning.scene import PlanningScene

    class TodayScene(PlanningScene):
        """The planning scene before #17: the approach's contact region rebuilt both octrees."""

        def allow_finger_contact(self, region: Any) -> None:
            self.contact_region = region
            self._rebuild_observed()

    return TodayScene


def _today_scorer(cfg: Any) -> Any:
    from cell.scoring.inference import FoldedPointNet
    from cell.scoring.scorers import NetworkScorer
    from cell.scoring.weights import shipped_weights

    scorer = NetworkScorer(cfg.scoring, str(shipped_weights(2)), expect_model="pointnetgpd")
    folded = FoldedPointNet(scorer._net, cfg.scoring.batch_size)  # type: ignore[arg-type]

    class TodayScorer:
        name = "pointnetgpd (folded fp32, every crop point)"

        def __call__(self, grasps: list[Any], cloud: Any) -> np.ndarray:
            crops, valid = scorer.crops(grasps, cloud)
            q = np.zeros(len(grasps))
            if valid.any():
                q[valid] = folded.probabilities(torch.from_numpy(crops[valid])).numpy()[:, -1]
            return np.clip(q, 0.0, 1.0)

    return TodayScorer()


def _frames() -> list[tuple[str, Any]]:
    from cell.config import load_config
    from cell.experiment.sim.scenes import capture_scene

    out = []
    for seed in SEEDS:
        for n in OBJECTS:
            frame, _ = capture_scene(load_config(overrides=[f"scene.objects={n}", f"scene.seed={seed}"]))
            out.append((f"seed {seed}, {n} objects", frame))
    return out


def _decide(path: _Path, frame: Any, cfg: Any, kin: Any) -> None:
    """One attempt's decision on ``frame``, timed per stage into ``path``."""
    from cell.grasping import gpg, push_kernel
    from cell.grasping.gpg import sample_grasps
    from cell.grasping.hand import ROBOTIQ_2F85
    from cell.perception import process_frame
    from cell.planning.grasp_motion import GraspPlan, plan_grasp
    from cell.planning.scene import add_table_and_bin
    from cell.planning.self_filter import not_objects

    t0 = time.perf_counter()
    p = cfg.perception  # as the supervisor perceives: the bin and the robot (at home) left out
    per = process_frame(frame, p, not_objects(cfg, kin, np.asarray(cfg.robot.home, float)))
    t1 = time.perf_counter()
    tm: dict[str, float] = {}
    gpg.push_grid = path.kernel  # same results either way (tests/test_gpg_kernel.py)
    try:
        grasps = sample_grasps(
            per.cloud, per.plane, ROBOTIQ_2F85, cfg.sampling, np.random.default_rng(0), timings=tm, views=per.views
        )
    finally:
        gpg.push_grid = push_kernel.push_grid
    engine = getattr(path.scorer, "_engine", None)  # the new scorer's PointNet engine counts its work
    ran = list(engine.tally) if engine is not None else [0, 0]
    t2 = time.perf_counter()
    q = path.scorer(grasps, per.cloud)
    t3 = time.perf_counter()
    scene = path.scene_cls(kin, octree_resolution=cfg.planning.octree_resolution)
    add_table_and_bin(scene, cfg.world, padding=cfg.planning.bin_padding)
    scene.set_observed_cloud(per.scene_cloud, min_z=cfg.world.table_top_z + cfg.planning.table_clearance)
    t4 = time.perf_counter()
    order = np.argsort(-q, kind="stable")[: cfg.supervisor.max_plan_candidates]
    chosen = -1
    home = np.asarray(cfg.robot.home, float)
    for i in order:
        if isinstance(plan_grasp(grasps[i], home, scene, cfg), GraspPlan):
            chosen = int(i)
            break
    t5 = time.perf_counter()
    for key, dt in (("perceive", t1 - t0), ("sample", t2 - t1), ("score", t3 - t2), ("plan", t5 - t3)):
        path.add(key, dt)
    for key in ("sampling", "collision", "crop"):
        path.add(f"  {key}", tm.get(key, float("nan")))
    path.add("  planning scene", t4 - t3)
    path.add("  plans to the first feasible", t5 - t4)
    path.add("decision", t5 - t0)
    path.chosen.append((len(grasps), chosen))
    if engine is not None:  # the work the floor counts: fc once per crop, the rest per distinct point
        crops_run, points_run = engine.tally[0] - ran[0], engine.tally[1] - ran[1]
        fc = model_gflop(0, True)
        path.flop.append((model_gflop(1, True) - fc) * points_run + fc * crops_run)


def run(threads: int = 2, repeats: int = 2) -> str:
    from cell.config import load_config
    from cell.grasping import push_kernel
    from cell.planning.kinematics import kinematics_from_config
    from cell.planning.scene import PlanningScene
    from cell.scoring import make_scorer

    torch.set_num_threads(threads)
    cfg = load_config(overrides=[f"scoring.threads={threads}"])
    kin = kinematics_from_config(cfg)
    frames = _frames()
    new = make_scorer("pointnetgpd", cfg.scoring)
    paths = [
        _Path("today", _today_scorer(cfg), _today_scene_cls(), None),
        _Path("new", new, PlanningScene, push_kernel.push_grid),
    ]
    if new.precision == "bf16":  # the same new path in fp32: what bf16 gains and changes here
        fp32_cfg = cfg.scoring.model_copy(update={"precision": "fp32"})
        paths.append(_Path("new fp32", make_scorer("pointnetgpd", fp32_cfg), PlanningScene, push_kernel.push_grid))
    for p in paths:  # warm-up: imports, thread pools, TOPP-RA's first call
        _decide(p, frames[0][1], cfg, kin)
        p.stage_ms.clear()
        p.chosen.clear()
    for k, (_, frame) in enumerate(frames * repeats):
        for p in paths if k % 2 == 0 else paths[::-1]:  # which goes first alternates
            _decide(p, frame, cfg, kin)
    return _table(paths, frames * repeats, new, threads)


def _table(paths: list[_Path], frames: list[tuple[str, Any]], new: Any, threads: int) -> str:
    today, fast = paths[:2]
    other = paths[2] if len(paths) > 2 else None  # the new path in fp32, where new runs bf16
    rates = matmul_rates()
    fp32, bf16 = rates["fp32"], rates["bf16"]
    same = sum(a == b for a, b in zip(today.chosen, fast.chosen, strict=True))
    lines = [
        f"cell bench decision: {len(frames)} decisions (piles, seeds {SEEDS[0]}-{SEEDS[-1]}, {OBJECTS} objects), "
        f"{threads} threads, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores",
        f"new scorer: {new.engine}",
        f"matmul (2048x128 @ 128x1024) here: fp32 {fp32:.0f} GFLOP/s, bf16 {bf16:.0f} GFLOP/s",
        "",
        f"{'stage (median ms)':32s} {'today':>8s} {'new':>8s} {'ratio':>7s} {'floor':>8s}"
        + (f" {'new fp32':>8s} {'fp32/bf16':>9s}" if other else ""),
    ]
    floor = 1e3 * statistics.median(fast.flop) / (bf16 if new.precision == "bf16" else fp32)
    for key in today.stage_ms:
        a, b = today.stage_ms[key], fast.stage_ms[key]
        ratio = statistics.median(x / y for x, y in zip(a, b, strict=True) if y > 0)
        f = f"{floor:8.1f}" if key == "score" else f"{'-':>8s}"
        line = f"{key:32s} {statistics.median(a):8.1f} {statistics.median(b):8.1f} {ratio:6.2f}x {f}"
        if other:
            c = other.stage_ms[key]
            r32 = statistics.median(x / y for x, y in zip(c, b, strict=True) if y > 0)
            line += f" {statistics.median(c):8.1f} {r32:8.2f}x"
        lines.append(line)
    lines.append("")
    lines.append(
        f"same chosen grasp on both paths: {same}/{len(frames)} attempts; candidates per attempt "
        f"{statistics.median(c for c, _ in fast.chosen):.0f} (median)"
    )
    if other:
        same32 = sum(a == b for a, b in zip(other.chosen, fast.chosen, strict=True))
        lines.append(f"same chosen grasp, new in bf16 and in fp32: {same32}/{len(frames)} attempts")
    lines.append(
        f"score floor: the network's FLOPs on the distinct crop points the engine ran "
        f"({statistics.median(fast.flop):.1f} GFLOP "
        f"per attempt, median) at the matmul rate above: fp32 {1e3 * statistics.median(fast.flop) / fp32:.0f} ms, "
        f"bf16 {1e3 * statistics.median(fast.flop) / bf16:.0f} ms"
    )
    return "\n".join(lines)
