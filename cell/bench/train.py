"""`cell bench train`: training samples per second of today's step and the fast one, in this
process, against the FLOP floor.

Paths (batch 32, 256 of each crop's 1000 points, Adam, the paper's offset augmentation, the
2-class PointNetGPD): ``old`` = today's step (the conv1d module in fp32, each batch prepared
inline), ``fast fp32`` / ``fast bf16`` = cell/training/fast.py with batches prepared in the
background thread (bf16 only where the CPU has bf16 units: elsewhere oneDNN emulates it at a
few percent of the fp32 rate). Each round runs every path for ``batches`` batches, the order
rotating between rounds; a path's rate is its median over rounds and ``ratio`` is old / path
per round, then the median (the machine is shared: ratios in one process, not absolute times).
Synthetic crops (cell/training/synthetic.py): the step's cost does not depend on the values.

Floor: FLOPs per sample / this process's matmul rate for the widest layer's shape,
(8192 x 128) @ (128 x 1024). A conventional step does each per-point product three times
(forward, weight gradient, input gradient); the fast step does the widest one once (its two
gradients come from 128 x 128 statistics), so it has its own, lower floor.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from typing import Any

import numpy as np
import torch

from cell.bench.score import matmul_rates

BATCH, POINTS, STORED = 32, 256, 1000
STACK = [(3, 64), (64, 128), (128, 1024)]  # the per-point layers of the T-Net and of the features
HEAD = [(1024, 512), (512, 256)]


def step_gflop(points: int = POINTS, fused: bool = False, classes: int = 2) -> float:
    """GFLOP (multiply + add) of one training sample: forward + the two gradient products of every
    layer; ``fused``: the widest per-point layer's forward only (cell/training/fast.py)."""
    per_point = sum(3 * a * b for a, b in STACK[:-1])
    a, b = STACK[-1]
    per_point += (1 if fused else 3) * a * b
    head = 3 * sum(x * y for x, y in HEAD)
    fc = head + 3 * 256 * 9 + 3 * 256 * classes
    return 2.0 * 2 * (points * per_point) / 1e9 + 2.0 * fc / 1e9  # two per-point stacks


def _setup(tmp: str) -> Any:
    from cell.training.data import load_split
    from cell.training.synthetic import write_synthetic_dataset

    ds = write_synthetic_dataset(tmp, grasps_per_object=40, objects=2, points=STORED, test_objects=0)
    return load_split(ds, "train", "all", 2)


def _path(name: str, train_set: Any, batches: int) -> Any:
    from cell.scoring.pointnet import PointNetGPD, gaussian_init
    from cell.training.loader import BatchLoader
    from cell.training.train import make_forward

    model = PointNetGPD(2)
    gaussian_init(model, 0)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    engine, precision = ("reference", "fp32") if name == "old" else ("fast", name.split()[-1])
    forward = make_forward(model, engine, precision)
    loss_fn = torch.nn.CrossEntropyLoss()
    rng = np.random.default_rng(0)

    def run() -> float:
        order = rng.permutation(len(train_set))[: batches * BATCH]
        loader = BatchLoader(
            train_set, order, BATCH, rng, points=POINTS, augment=True, max_offset=0.01,
            model="pointnetgpd", ahead=0 if name == "old" else 2,
        )  # fmt: skip
        t = time.perf_counter()
        for x, y in loader:
            opt.zero_grad(set_to_none=True)
            loss = loss_fn(forward(x), y)
            loss.backward()
            opt.step()
        return batches * BATCH / (time.perf_counter() - t)

    return run


def run(threads: tuple[int, ...] = (2, 1), rounds: int = 3, batches: int = 3) -> str:
    """The table at each thread count (2 = the target; 1 shows how much of it is threading)."""
    return "\n\n".join(_run(t, rounds, batches) for t in threads)


def _run(threads: int, rounds: int, batches: int) -> str:
    from cell.scoring.inference import cpu_support

    torch.set_num_threads(threads)
    support = cpu_support()
    names = ["old", "fast fp32"] + (["fast bf16"] if support.bf16 else [])
    with tempfile.TemporaryDirectory() as tmp:
        train_set = _setup(tmp)
        paths = {n: _path(n, train_set, batches) for n in names}
        for p in paths.values():  # warm-up: allocations, oneDNN kernels, numba's compiled loops
            p()
        rates: dict[str, list[float]] = {n: [] for n in names}
        for r in range(rounds):
            for n in names[r % len(names) :] + names[: r % len(names)]:
                rates[n].append(paths[n]())
    shape = (BATCH * POINTS, 128, 1024)
    mm = matmul_rates(shape)  # fp32 and bf16 timed in turn
    if not support.bf16:
        mm.pop("bf16")  # emulated: no floor worth printing
    conv, fused = step_gflop(), step_gflop(fused=True)
    lines = [
        f"cell bench train: 2-class PointNetGPD, batch {BATCH}, {POINTS} of {STORED} points, Adam, "
        f"torch {torch.__version__}, {threads} threads, "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores",
        f"CPU: {support.describe()}; matmul {shape[0]}x{shape[1]} @ {shape[1]}x{shape[2]}: "
        + ", ".join(f"{k} {v:.0f} GFLOP/s" for k, v in mm.items()),
        f"FLOPs per training sample: conventional step {1e3 * conv:.0f} MFLOP, fast step {1e3 * fused:.0f} MFLOP",
        "",
        f"{'path':12s} {'samples/s':>10s} {'ratio':>7s} {'x fp32 floor':>13s}   "
        f"({rounds} rounds of {batches} batches, median)",
    ]
    floor32 = mm["fp32"] / conv  # samples/s of a conventional step at the fp32 matmul rate
    for n in names:
        ratio = statistics.median(b / a for a, b in zip(rates["old"], rates[n], strict=True))
        rate = statistics.median(rates[n])
        lines.append(f"{n:12s} {rate:10.1f} {ratio:6.2f}x {floor32 / rate:12.2f}x")
    lines += [
        "",
        "ratio = path samples/s / old samples/s (per round, median); x fp32 floor = time per sample / "
        "(conventional step FLOPs / fp32 matmul rate)",
        "floors (samples/s): "
        + ", ".join(
            f"{kind} {prec} {rate / fl:.0f}"
            for prec, rate in mm.items()
            for kind, fl in (("conventional", conv), ("fast", fused))
        ),
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
