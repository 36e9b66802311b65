"""`cell bench plan`: IK + paths + TOPP-RA wall time per grasp (the whole staged motion:
pre-grasp, approach, lift, transit, home) and the share of top-10 candidates that are plannable.

Scenes: simulated 5-object piles (seeds 0..n-1), one camera frame each, perceived, sampled with
GPG and ranked by the antipodal scorer; the top 10 candidates are each planned from home into a
planning scene built from the perceived cloud. Medians over all planned candidates (wall clock).
"""

from __future__ import annotations

import os
import statistics
import time
from collections import Counter
from typing import Any

import numpy as np

STAGE_KEYS = ("ik", "approach_path", "pre_grasp_path", "attach", "lift_path", "transit_path", "home_path", "timing")


def _candidates(seed: int, objects: int) -> tuple[Any, Any, list[Any]]:
    from cell.config import load_config
    from cell.experiment.sim.scenes import capture_scene
    from cell.grasping.gpg import sample_grasps
    from cell.grasping.hand import ROBOTIQ_2F85
    from cell.perception import process_frame
    from cell.perception.fixtures import cell_fixtures
    from cell.scoring import make_scorer

    cfg = load_config(overrides=[f"scene.objects={objects}", f"scene.seed={seed}"])
    frame, _ = capture_scene(cfg)
    per = process_frame(frame, cfg.perception, cell_fixtures(cfg))
    grasps = sample_grasps(per.cloud, per.plane, ROBOTIQ_2F85, cfg.sampling, np.random.default_rng(seed))
    if not grasps:
        return cfg, per, []
    scores = make_scorer("antipodal", cfg.scoring)(grasps, per.cloud)
    order = np.argsort(-np.asarray(scores), kind="stable")[:10]
    return cfg, per, [grasps[i] for i in order]


def run(scenes: int = 4, objects: int = 5) -> str:
    from cell.planning.grasp_motion import GraspPlan, plan_grasp
    from cell.planning.kinematics import kinematics_from_config
    from cell.planning.scene import scene_from_config

    totals: list[float] = []
    cpu: list[float] = []
    ok_totals: list[float] = []
    per_stage: dict[str, list[float]] = {k: [] for k in STAGE_KEYS}
    reasons: Counter[str] = Counter()
    n_ok = n_all = 0
    kin = None
    build_ms: list[float] = []
    warmed = False
    skipped: list[str] = []
    for seed in range(scenes):
        try:
            cfg, per, cands = _candidates(seed, objects)
        except Exception as exc:  # a perception/sampling failure is not a planning figure: say so, go on
            skipped.append(f"seed {seed}: {type(exc).__name__}: {exc}")
            continue
        if kin is None:
            kin = kinematics_from_config(cfg)
        t = time.perf_counter()
        scene = scene_from_config(kin, cfg, per.scene_cloud)
        build_ms.append((time.perf_counter() - t) * 1e3)
        home = np.asarray(cfg.robot.home)
        if not warmed and cands:  # first call imports toppra/OMPL: not part of the figure
            plan_grasp(cands[0], home, scene, cfg)
            warmed = True
        for g in cands:
            t, c = time.perf_counter(), time.process_time()
            res = plan_grasp(g, home, scene, cfg)
            dt = (time.perf_counter() - t) * 1e3
            cpu.append((time.process_time() - c) * 1e3)
            totals.append(dt)
            n_all += 1
            if isinstance(res, GraspPlan):
                n_ok += 1
                ok_totals.append(dt)
                for k in STAGE_KEYS:
                    per_stage[k].append(res.timings.get(k, 0.0) * 1e3)
            else:
                reasons[f"{res.reason} ({res.stage})"] += 1

    def med(v: list[float]) -> str:
        return f"{statistics.median(v):8.1f}" if v else "       -"

    def p90(v: list[float]) -> str:
        return f"{float(np.percentile(v, 90)):8.1f}" if v else "       -"

    lines = [
        f"cell bench plan: {scenes} simulated piles of {objects} objects (seeds 0..{scenes - 1}), top-10 "
        f"antipodal-ranked GPG candidates each, planned from home; load average {os.getloadavg()[0]:.1f} "
        f"on {os.cpu_count()} cores",
        "",
        f"{'':34s} {'median ms':>9s} {'p90 ms':>8s} {'n':>4s}",
        f"{'per grasp, all candidates':34s} {med(totals)} {p90(totals)} {len(totals):4d}",
        f"{'per grasp, plannable':34s} {med(ok_totals)} {p90(ok_totals)} {len(ok_totals):4d}",
        f"{'per grasp, CPU time of this process':34s} {med(cpu)} {p90(cpu)} {len(cpu):4d}",
        f"{'  IK of the grasp':34s} {med(per_stage['ik'])}",
        f"{'  approach line (IK + checks)':34s} {med(per_stage['approach_path'])}",
        f"{'  pre-grasp joint path':34s} {med(per_stage['pre_grasp_path'])}",
        f"{'  attach object':34s} {med(per_stage['attach'])}",
        f"{'  lift line':34s} {med(per_stage['lift_path'])}",
        f"{'  transit joint path':34s} {med(per_stage['transit_path'])}",
        f"{'  home joint path':34s} {med(per_stage['home_path'])}",
        f"{'  TOPP-RA (5 trajectories)':34s} {med(per_stage['timing'])}",
        f"{'planning scene build (per frame)':34s} {med(build_ms)}",
        "",
        f"plannable share of the top-10 candidates: {n_ok}/{n_all} = {100.0 * n_ok / max(n_all, 1):.0f}%",
        "target: median under 150 ms per grasp (wall; the CPU line shows it without other load)",
    ]
    if reasons:
        lines.append("rejections: " + ", ".join(f"{k} x{v}" for k, v in reasons.most_common()))
    for s in skipped:
        lines.append(f"scene skipped (before planning): {s}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
