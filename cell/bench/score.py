"""`cell bench score`: PointNetGPD scoring time at the real batch shapes, per engine, against the
matrix-product floor of this CPU.

Engines: naive = the training model in eval mode (conv1d + BatchNorm) in batches of 64;
folded = ``FoldedPointNet`` (BatchNorm folded, plain matrix products, chunks of 8: the path
before #17); engine = ``PointNetEngine`` (each crop's distinct points only, the widest layer's
bias and ReLU after the pool) in fp32 and in bf16. bf16 runs on AMX / AVX512-BF16 units; on a
CPU without them oneDNN emulates it at a few percent of the fp32 rate: not timed there (nan). Inputs, 256
candidates each: ``dense`` = random crops with no repeated point (the worst case), ``real`` =
the scorer's crops of GPG candidates on a simulated pile (seed 100), which repeat points as
``resample`` fills a small crop. Floor = the network's FLOPs on the points it must see (all of
a dense crop, the distinct points of a real one) at this process's matmul rate for the engine's
widest layer, (2048 x 128) @ (128 x 1024); ``x floor`` compares the engine with the floor of
its own precision. Best of 2 after a warm-up (wall clock), the engines (and the two matmul rates)
timed in turn so that on a shared machine their ratios see the same load.
"""

from __future__ import annotations

import os

import numpy as np
import torch

from cell.bench.timing import best_times
from cell.scoring.inference import FoldedPointNet, PointNetEngine, cpu_support, unique_rows

CANDIDATES = 256


def matmul_rates(shape: tuple[int, int, int] = (2048, 128, 1024), repeats: int = 10) -> dict[str, float]:
    """GFLOP/s of ``shape`` in fp32 and bf16, timed in turn (the same load for both)."""
    m, k, n = shape
    a, b = torch.randn(m, k), torch.randn(k, n)
    a16, b16 = a.bfloat16(), b.bfloat16()
    t = best_times({"fp32": lambda: torch.mm(a, b), "bf16": lambda: torch.mm(a16, b16)}, repeats)
    return {key: 2.0 * m * k * n / s / 1e9 for key, s in t.items()}


def model_gflop(points: int, tnet: bool) -> float:
    """FLOPs (multiply + add) of one candidate: the per-point MLPs dominate."""
    per_point = 3 * 64 + 64 * 128 + 128 * 1024
    fc = 1024 * 512 + 512 * 256 + 256 * 9
    stacks = 2 if tnet else 1
    return 2.0 * stacks * (points * per_point + fc) / 1e9


def _real_crops(points: int) -> np.ndarray:
    """The scorer's crops of a simulated pile's GPG candidates, ``points`` per crop."""
    from cell.config import load_config
    from cell.experiment.sim.scenes import capture_scene
    from cell.grasping.crop import resample
    from cell.grasping.gpg import sample_grasps
    from cell.grasping.hand import ROBOTIQ_2F85
    from cell.perception import process_frame
    from cell.perception.fixtures import cell_fixtures

    cfg = load_config(overrides=["scene.objects=5", "scene.seed=100"])
    frame, _ = capture_scene(cfg)
    per = process_frame(frame, cfg.perception, cell_fixtures(cfg))
    grasps = sample_grasps(per.cloud, per.plane, ROBOTIQ_2F85, cfg.sampling, np.random.default_rng(0))
    rng = np.random.default_rng(0)
    crops = [resample(g.points_in_hand, points, rng) for g in grasps if g.points_in_hand is not None]
    return np.stack([crops[i % len(crops)] for i in range(CANDIDATES)]).astype(np.float32)


def run(threads: int = 2, repeats: int = 2) -> str:
    from cell.scoring.weights import load_weights, shipped_weights

    torch.set_num_threads(threads)
    net, _ = load_weights(shipped_weights(2))
    support = cpu_support()
    rate = matmul_rates()
    engines = {p: PointNetEngine(net, p, threads=threads) for p in ("fp32", "bf16")}  # type: ignore[arg-type]
    folded = FoldedPointNet(net)  # type: ignore[arg-type]
    emul = "" if support.bf16 else " emul."
    best = "bf16" if support.bf16 else "fp32"  # what ``precision = auto`` runs here
    lines = [
        f"cell bench score: shipped 2-class PointNetGPD, {CANDIDATES} candidates, torch {torch.__version__}, "
        f"{threads} threads, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores",
        f"CPU: {support.describe()}; matmul (2048x128 @ 128x1024): fp32 {rate['fp32']:.0f} GFLOP/s, "
        f"bf16 {rate['bf16']:.1f} GFLOP/s{emul}",
        "",
        f"{'crops':6s} {'points':>6s} {'distinct':>8s} {'naive':>8s} {'folded':>8s} {'eng fp32':>8s} "
        f"{'eng bf16':>8s} {'floor32':>8s} {'floor16':>8s} {'x floor':>8s}   (ms)",
    ]

    def naive(x: torch.Tensor) -> None:
        with torch.inference_mode():
            for i in range(0, len(x), 64):
                net(x[i : i + 64])

    for points in (256, 1000):
        dense = (np.random.default_rng(points).standard_normal((CANDIDATES, points, 3)) * 0.02).astype(np.float32)
        for name, crops in (("dense", dense), ("real", _real_crops(points))):
            x = torch.from_numpy(crops)
            distinct = int(unique_rows(crops)[1].sum())
            fc = model_gflop(0, True)
            flop = (model_gflop(1, True) - fc) * distinct + fc * CANDIDATES
            fns = {
                "naive": lambda x=x: naive(x),
                "folded": lambda x=x: folded.logits(x),
                "fp32": lambda c=crops: engines["fp32"].logits(c),
                "bf16": lambda c=crops: engines["bf16"].logits(c),
            }
            if not support.bf16:  # emulated bf16 runs at a few percent of fp32: not worth minutes of waiting
                del fns["bf16"]
            t = {"bf16": np.nan} | best_times(fns, repeats)
            floor = {k: flop / r for k, r in rate.items()}
            lines.append(
                f"{name:6s} {points:6d} {distinct / CANDIDATES:8.0f} {1e3 * t['naive']:8.1f} {1e3 * t['folded']:8.1f} "
                f"{1e3 * t['fp32']:8.1f} {1e3 * t['bf16']:8.1f} {1e3 * floor['fp32']:8.1f} {1e3 * floor['bf16']:8.1f} "
                f"{t[best] / floor[best]:7.2f}x"
            )
    lines += [
        "",
        f"distinct = points per crop the engine computes; x floor = engine {best} time / floor of the same precision",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
