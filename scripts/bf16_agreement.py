"""bf16 against fp32 scoring on real candidates: the same decisions? how much faster? (issue #17)

For each seeded simulated pile (seeds ``--seeds``, 5 and 3 objects), one camera frame, GPG
candidates and the scorer's crops as ``cell run`` makes them; then the shipped 2-class
PointNetGPD scores them three ways: the training model in eval mode (fp32 reference), the
scoring engine in fp32 and in bf16. Per pile: max |delta p| (bf16 vs fp32 engine, fp32 engine vs
the reference), whether the top-1 candidate is the same, the top-10 overlap, fp32's gap between
its first two candidates (a tie closer than bf16's error can flip), and the engines' times on
those crops, fp32 and bf16 interleaved (best of ``--repeats`` each, same process) so that the
ratio sees the same load. bf16 on a CPU without bf16 units is emulated: slow, but the
agreement numbers still hold.

    PYTHONPATH=. nice -n 5 python3 scripts/bf16_agreement.py --seeds 100-119 --threads 2
"""

from __future__ import annotations

import argparse
import os
import statistics

import numpy as np
import torch

from cell.bench.timing import best_time


def _scenes(seeds: range, objects: tuple[int, ...]):
    from cell.config import load_config
    from cell.experiment.sim.scenes import capture_scene
    from cell.grasping.gpg import sample_grasps
    from cell.grasping.hand import ROBOTIQ_2F85
    from cell.perception import process_frame
    from cell.scoring import make_scorer

    for seed in seeds:
        for n in objects:
            cfg = load_config(overrides=[f"scene.objects={n}", f"scene.seed={seed}", "scoring.precision=fp32"])
            frame, _ = capture_scene(cfg)
            per = process_frame(frame, cfg.perception)
            grasps = sample_grasps(per.cloud, per.plane, ROBOTIQ_2F85, cfg.sampling, np.random.default_rng(0))
            scorer = make_scorer("pointnetgpd", cfg.scoring)
            crops, valid = scorer.crops(grasps, per.cloud)
            yield f"{seed}/{n}", scorer._net, crops[valid]  # type: ignore[attr-defined]


def main() -> None:
    from cell.scoring.inference import PointNetEngine, cpu_support

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="100-119", help="first-last (inclusive)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    lo, hi = (int(s) for s in args.seeds.split("-"))
    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, CPU: {cpu_support().describe()}, {args.threads} threads, "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    print(
        f"{'pile':8s} {'cands':>5s} {'dp bf16':>8s} {'dp fp32':>8s} {'top1':>4s} {'top10':>5s} "
        f"{'gap12':>8s} {'fp32 ms':>8s} {'bf16 ms':>8s} {'ratio':>6s}"
    )
    rows = []
    engines: dict[str, PointNetEngine] = {}
    for name, net, crops in _scenes(range(lo, hi + 1), (5, 3)):
        if not engines:
            engines = {p: PointNetEngine(net, p) for p in ("fp32", "bf16")}
            for e in engines.values():
                e.logits(crops)  # warm-up
        with torch.inference_mode():
            ref = torch.softmax(net(torch.from_numpy(crops)), dim=1)[:, -1].numpy()
        p = {k: e.probabilities(crops)[:, -1].numpy() for k, e in engines.items()}
        again = engines["bf16"].probabilities(crops)[:, -1].numpy()
        t = {k: float("inf") for k in engines}
        for k in ("fp32", "bf16", "bf16", "fp32"):  # interleaved: both see the same load
            t[k] = min(t[k], best_time(lambda e=engines[k], c=crops: e.logits(c), max(1, args.repeats // 2)))
        o32, o16 = np.argsort(-p["fp32"], kind="stable"), np.argsort(-p["bf16"], kind="stable")
        row = {
            "cands": len(crops),
            "dp16": float(np.abs(p["bf16"] - p["fp32"]).max()),
            "dp32": float(np.abs(p["fp32"] - ref).max()),
            "top1": bool(o32[0] == o16[0]),
            "top10": len(set(o32[:10]) & set(o16[:10])),
            "gap": float(p["fp32"][o32[0]] - p["fp32"][o32[1]]),
            "t32": t["fp32"],
            "t16": t["bf16"],
            "repeatable": bool(np.array_equal(again, p["bf16"])),
            "rank16": int(np.where(o16 == o32[0])[0][0]),
        }
        rows.append(row)
        print(
            f"{name:8s} {row['cands']:5d} {row['dp16']:8.4f} {row['dp32']:8.1e} {'=' if row['top1'] else 'X':>4s} "
            f"{row['top10']:5d} {row['gap']:8.4f} {1e3 * row['t32']:8.1f} {1e3 * row['t16']:8.1f} "
            f"{row['t32'] / row['t16']:5.2f}x",
            flush=True,
        )
    n = len(rows)
    flips = [r for r in rows if not r["top1"]]
    close = [r for r in rows if r["gap"] < r["dp16"]]
    print()
    print(f"piles {n}; candidates per pile median {statistics.median(r['cands'] for r in rows):.0f}")
    print(
        f"top-1 same: {n - len(flips)}/{n}; top-10 overlap median {statistics.median(r['top10'] for r in rows)}, "
        f"min {min(r['top10'] for r in rows)}; fp32's top-1 at bf16 rank {[r['rank16'] for r in flips]}"
    )
    print(
        f"max |dp| bf16 vs fp32: median {statistics.median(r['dp16'] for r in rows):.4f}, "
        f"max {max(r['dp16'] for r in rows):.4f}; "
        f"fp32 engine vs training model max {max(r['dp32'] for r in rows):.1e}"
    )
    print(
        f"close ties (fp32 top-2 gap < bf16 max |dp|): {len(close)}, of which flipped "
        f"{sum(not r['top1'] for r in close)}; flips with a wider gap: {sum(r['gap'] >= r['dp16'] for r in flips)}; "
        f"gaps of the flips {[round(r['gap'], 4) for r in flips]}"
    )
    print(f"bf16 repeatable bit for bit in this process: {sum(r['repeatable'] for r in rows)}/{n}")
    print(
        f"time fp32 / bf16 per pile: median {statistics.median(r['t32'] / r['t16'] for r in rows):.2f}x; "
        f"fp32 median {1e3 * statistics.median(r['t32'] for r in rows):.1f} ms, "
        f"bf16 median {1e3 * statistics.median(r['t16'] for r in rows):.1f} ms; "
        f"load average now {os.getloadavg()[0]:.1f}"
    )


if __name__ == "__main__":
    main()
