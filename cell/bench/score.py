"""`cell bench score`: PointNetGPD candidates per second, naive PyTorch vs the folded path.

Naive = the training model in eval mode under ``torch.no_grad`` (conv1d + BatchNorm) in batches
of 64 candidates, and the same in the optimised path's small chunks (to separate the two
effects); optimised = ``FoldedPointNet`` (BatchNorm folded, plain matrix products,
``torch.inference_mode``, chunks of 8 so the (chunk x points) x 1024 activations stay in
cache). The floor is the model's FLOPs at the machine's measured fp32 matrix-product rate.
"""

from __future__ import annotations

import torch

from cell.bench.timing import best_time
from cell.scoring.inference import FoldedPointNet
from cell.scoring.pointnet import PointNetGPD, gaussian_init


def matmul_gflops(n: int = 1024, repeats: int = 5) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    return 2.0 * n**3 / best_time(lambda: torch.mm(a, b), repeats) / 1e9


def model_gflop(points: int, tnet: bool) -> float:
    """FLOPs (multiply + add) of one candidate: the per-point MLPs dominate."""
    per_point = 3 * 64 + 64 * 128 + 128 * 1024
    fc = 1024 * 512 + 512 * 256 + 256 * 9
    stacks = 2 if tnet else 1
    return 2.0 * stacks * (points * per_point + fc) / 1e9


def run(threads: int = 2, chunk: int = 8, naive_batch: int = 64, repeats: int = 2) -> str:
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    peak = matmul_gflops()
    lines = [
        f"PointNetGPD scoring, torch {torch.__version__}, {threads} threads; naive batches of {naive_batch}, "
        f"folded chunks of {chunk} candidates; candidates/s (best of {repeats} after a warm-up)",
        f"fp32 matmul (1024^3): {peak:.1f} GFLOP/s",
        "",
        f"{'model':10s} {'points':>6s} {'cands':>6s} {'naive':>8s} {'naive/' + str(chunk):>8s} {'folded':>8s} "
        f"{'speed-up':>8s} {'floor':>8s} {'ms/cand':>8s}",
    ]
    for tnet in (True, False):
        model = PointNetGPD(2, use_tnet=tnet)
        gaussian_init(model, 0)
        model.eval()
        folded = FoldedPointNet(model, batch_size=chunk)

        def naive(x: torch.Tensor, batch: int, model: PointNetGPD = model) -> None:
            with torch.no_grad():
                for i in range(0, len(x), batch):
                    model(x[i : i + batch])

        for points in (500, 1000):
            for cands in (100, 500):
                x = torch.randn(cands, points, 3) * 0.02
                t_naive = best_time(lambda x=x: naive(x, naive_batch), repeats)
                t_small = best_time(lambda x=x: naive(x, chunk), repeats)
                t_fold = best_time(lambda x=x, folded=folded: folded.logits(x), repeats)
                floor = peak / model_gflop(points, tnet)
                lines.append(
                    f"{'T-Net' if tnet else 'no T-Net':10s} {points:6d} {cands:6d} {cands / t_naive:8.1f} "
                    f"{cands / t_small:8.1f} {cands / t_fold:8.1f} {t_naive / t_fold:7.2f}x {floor:8.1f} "
                    f"{1e3 * t_fold / cands:8.2f}"
                )
    lines.append("")
    lines.append("candidates/s; speed-up = folded vs naive; floor = matmul rate / model FLOPs per candidate")
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
