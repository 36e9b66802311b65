"""`cell bench detect`: frame -> grasp candidates, split into cloud processing, sampling,
collision filtering and the scoring crop, with the number of candidates. Medians over repeats
(wall-clock) on a simulated 5-object pile (seed 7) and a synthetic box + cylinder frame."""

from __future__ import annotations

import os
import statistics
from typing import Any

import numpy as np

STAGES = (
    ("perception.cloud", "back-project + crop + voxel"),
    ("perception.plane", "RANSAC support plane"),
    ("perception.normals", "normals (objects only)"),
    ("perception", "cloud processing, total"),
    ("sampling", "GPG sampling (frames, push)"),
    ("collision", "support plane, pull-back, exact check"),
    ("crop", "scoring crops (N = 500)"),
    ("total", "frame -> candidates"),
)


def _frames() -> list[tuple[str, Any, float]]:
    from cell.perception.synthetic import intrinsics, look_at, render, table_scene

    out: list[tuple[str, Any, float]] = []
    try:
        from cell.config import load_config
        from cell.experiment.sim.scenes import capture_scene

        frame, table = capture_scene(load_config(overrides=["scene.objects=5", "scene.seed=7"]))
        out.append(("sim pile, 5 objects, seed 7 (640x480)", frame, table))
    except ImportError:  # the simulator is optional for this benchmark
        pass
    k = intrinsics(640, 480)
    out.append(
        ("synthetic box + cylinder (640x480)", render(table_scene(), k, look_at((0.95, 0, 0.75), (0.5, 0, 0))), 0.0)
    )
    return out


def run(repeats: int = 7) -> str:
    from cell.config import CellConfig
    from cell.perception.detect import detect
    from cell.perception.work_area import perception_config_for

    lines = [
        f"cell bench detect: medians of {repeats} runs, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    ]
    cases = []
    for name, frame, table in _frames():
        cases.append((name + ", default sampling (200 samples)", frame, table, CellConfig()))
        if name.startswith("sim"):
            fewer = CellConfig(sampling={"num_samples": 150})
            cases.append((name + ", 150 samples", frame, table, fewer))
    for name, frame, table, cfg in cases:
        pcfg = perception_config_for(cfg, table)
        detect([frame], pcfg, cfg, np.random.default_rng(0))  # warm-up (imports, caches)
        runs = [detect([frame], pcfg, cfg, np.random.default_rng(0)) for _ in range(repeats)]
        d = runs[0]
        lines.append("")
        lines.append(
            f"{name}: {len(d.perception.cloud)} object points, {len(d.grasps)} candidates "
            f"({d.stats.get('hypotheses', 0)} hand placements tried)"
        )
        lines.append(f"  {'stage':<14} {'what':<40} {'ms':>8}")
        for key, what in STAGES:
            vals = [r.timings.get(key, float("nan")) for r in runs]
            lines.append(f"  {key:<14} {what:<40} {1000 * statistics.median(vals):8.1f}")
        per = 1000 * statistics.median(r.timings["total"] for r in runs) / max(len(d.grasps), 1)
        lines.append(f"  {'':<14} {'per candidate':<40} {per:8.2f}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
