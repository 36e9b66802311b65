"""`cell bench scale`: throughput of the two workloads through ``cell.executor`` at 1 and 2
local workers, and what the measured per-unit cost implies for a Ray cluster.

Dataset: objects (primitives + procedural) at the default DatasetConfig except the object list,
through ``cell.dataset.generate`` with the local executor; grasps scored per hour counts the
kept grasps (each with Q_fc + Q_gws, rendered and cropped). Evaluation: ``cell run``-equivalent
rounds (pile, antipodal scorer, no recording) through ``cell.experiment.parallel``. Each unit's
own time (measured in its worker) gives the per-unit cost used by the estimates.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

DATASET_GRASPS = 350_000  # paper Section IV-A
EVAL_ROUNDS = 1_000
CLUSTER_NODES = (1, 4, 16)
CORES_PER_NODE = 16  # one worker per core (threads per worker = 1)


def _ycb_dir() -> Path | None:
    env = os.environ.get("CELL_YCB_DIR")
    for d in ([Path(env)] if env else []) + [Path(__file__).resolve().parents[2].parent / "shared" / "ycb"]:
        if d.is_dir() and any(d.glob("*.urdf")):
            return d
    return None


def _dataset_config(objects: int) -> tuple[Any, str]:
    """The paper's objects (YCB scans) where present, else primitives + procedural meshes."""
    from cell.config.dataset import DatasetConfig

    ycb = _ycb_dir()
    if ycb is not None:
        return DatasetConfig(object_sets=["ycb"], objects_dir=str(ycb), max_objects=objects), "YCB"
    cfg = DatasetConfig(object_sets=["primitives", "procedural"], procedural_count=max(0, objects - 10))
    return cfg, "primitives+procedural"


def _dataset(workers: int, out: Path, objects: int) -> dict[str, Any]:
    from cell.dataset.generate import generate

    cfg, _ = _dataset_config(objects)
    t = time.perf_counter()
    generate(cfg, out, seed=0, workers=workers, executor="local", threads_per_worker=1, progress=False)
    wall = time.perf_counter() - t
    recs = [json.loads(p.read_text()) for p in sorted((out / "units").glob("*.json"))]
    grasps = sum(int(r.get("grasps") or 0) for r in recs)
    unit_s = sum(float(r.get("seconds") or 0.0) for r in recs)
    cpu_s = sum(float(r.get("cpu_seconds") or 0.0) for r in recs)
    return {"wall": wall, "units": len(recs), "grasps": grasps, "unit_s": unit_s, "cpu_s": cpu_s}


def _rounds(workers: int, out: Path, rounds: int) -> dict[str, Any]:
    from cell.experiment.parallel import run_parallel
    from cell.experiment.run import resolve_config

    cfg = resolve_config(
        protocol="pile",
        objects=2,
        rounds=rounds,
        seed=0,
        scorer="antipodal",
        classes=None,
        hand=None,
        objects_dir=None,
        gui=False,
        max_attempts=3,
        config=None,
        overrides=None,
    )
    t = time.perf_counter()
    s = run_parallel(cfg, out, workers=workers, executor="local", rerun=False, progress=False, threads_per_worker=1)
    wall = time.perf_counter() - t
    u = s["unit_wall_s"] or {"mean": 0.0, "n": 0}
    c = s["unit_cpu_s"] or {"mean": 0.0, "n": 0}
    return {
        "wall": wall,
        "units": s["rounds"],
        "attempts": s["attempts"],
        "unit_s": u["mean"] * u["n"],
        "cpu_s": c["mean"] * c["n"],
    }


def _hours(seconds: float) -> str:
    if seconds >= 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 60:.1f} min" if seconds >= 60 else f"{seconds:.0f} s"


def run(objects: int = 12, rounds: int = 4) -> str:
    cores = os.cpu_count() or 1
    load = os.getloadavg()[0]
    ds: dict[int, dict[str, Any]] = {}
    ev: dict[int, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="cell-bench-scale-") as tmp:
        for w in (1, 2):
            ds[w] = _dataset(w, Path(tmp) / f"ds{w}", objects)
            ev[w] = _rounds(w, Path(tmp) / f"run{w}", rounds)
    lines = [
        f"scale-out through cell.executor (local processes, 1 thread per worker); {cores} cores, "
        f"load average {load:.1f} at start (other processes share these cores)",
        "",
        f"{'workload':31s} {'workers':>7s} {'units':>5s} {'wall s':>7s} {'per hour':>9s} {'speed-up':>8s} "
        f"{'unit wall s':>11s} {'unit CPU s':>10s}",
    ]
    for name, res, count in (
        ("dataset (grasps scored)", ds, "grasps"),
        ("evaluation (rounds, pile of 2)", ev, "units"),
    ):
        for w in (1, 2):
            d = res[w]
            lines.append(
                f"{name:31s} {w:>7d} {d['units']:>5d} {d['wall']:>7.1f} {3600 * d[count] / d['wall']:>9.0f} "
                f"{res[1]['wall'] / d['wall']:>7.2f}x {d['unit_s']:>11.1f} {d['cpu_s']:>10.1f}"
            )
    # per-unit cost: CPU time of the units (their cost on a core of their own; wall time here is
    # inflated by whatever else runs on the machine), pooled over both runs
    per_grasp = (ds[1]["cpu_s"] + ds[2]["cpu_s"]) / max(1, ds[1]["grasps"] + ds[2]["grasps"])
    per_round = (ev[1]["cpu_s"] + ev[2]["cpu_s"]) / max(1, ev[1]["units"] + ev[2]["units"])
    # fixed cost of a run: worker spawn + imports + the parent's bookkeeping (wall minus unit time)
    start_ds = max(0.0, ds[1]["wall"] - ds[1]["unit_s"])
    start_ev = max(0.0, ev[1]["wall"] - ev[1]["unit_s"])
    _, objs = _dataset_config(objects)
    lines += [
        "",
        f"dataset objects: {objs}, default DatasetConfig; evaluation: antipodal scorer, arm, no recording",
        f"per-unit cost (CPU): {per_grasp * 1e3:.1f} ms per kept grasp ({ds[1]['grasps']} grasps in "
        f"{ds[1]['units']} objects per run); {per_round:.1f} s per round (a fresh cell built in the worker "
        f"+ the round; {ev[1]['attempts']} attempts in {ev[1]['units']} rounds: "
        f"{(ev[1]['cpu_s'] + ev[2]['cpu_s']) / max(1, ev[1]['attempts'] + ev[2]['attempts']):.1f} s per attempt); "
        f"fixed start-up {start_ds:.0f} s (dataset) / {start_ev:.0f} s (evaluation)",
        "",
        f"estimate on a Ray cluster of K nodes x {CORES_PER_NODE} cores, one worker per core: "
        "start-up + units x cost / workers (units are independent; Ray scheduling ~ms per unit)",
        f"{'K':>4s} {'workers':>8s} {f'{DATASET_GRASPS // 1000}k-grasp dataset':>20s} {f'{EVAL_ROUNDS} rounds':>12s}",
    ]
    for k in CLUSTER_NODES:
        n = k * CORES_PER_NODE
        t_ds = start_ds + DATASET_GRASPS * per_grasp / n
        t_ev = start_ev + EVAL_ROUNDS * per_round / n
        lines.append(f"{k:>4d} {n:>8d} {_hours(t_ds):>20s} {_hours(t_ev):>12s}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
