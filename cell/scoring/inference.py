"""Fast CPU inference for PointNetGPD: BatchNorm folded into the layers, plain matrix products.

The 1x1 convolutions of PointNet are a matrix product over all points of all candidates at
once ((B*N) x C_in by C_in x C_out); doing that with folded weights avoids the BatchNorm passes
and the conv1d overheads. Candidates go through in chunks so the (B*N) x 1024 activations stay
small (a few candidates per chunk keep them in cache: measured 2.5 ms/candidate at 1000 points
with chunks of 4-8 vs 6.6 ms with 64 on 2 cores). Outputs equal the training model's in eval mode (to float rounding).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from cell.executor.threads import pool
from cell.scoring.pointnet import PointNetGPD

Layer = tuple[torch.Tensor, torch.Tensor]  # (W^T: in x out, bias: out)


def fold(linear: nn.Conv1d | nn.Linear, bn: nn.BatchNorm1d | None) -> Layer:
    """(W^T, b) of ``bn(linear(x))`` as one affine map, for row-vector inputs."""
    w = linear.weight.detach().reshape(linear.weight.shape[0], -1).double()
    b = linear.bias.detach().double() if linear.bias is not None else torch.zeros(w.shape[0], dtype=w.dtype)
    if bn is not None:
        assert bn.running_mean is not None and bn.running_var is not None
        scale = bn.weight.detach().double() / torch.sqrt(bn.running_var.double() + bn.eps)
        w = w * scale[:, None]
        b = (b - bn.running_mean.double()) * scale + bn.bias.detach().double()
    return w.t().contiguous().float(), b.float()


def _fold_sequential(seq: nn.Sequential) -> list[Layer]:
    """Fold a [lin, bn, relu]* (+ final lin) stack into affine layers (ReLU between all but last)."""
    mods = list(seq)
    out: list[Layer] = []
    i = 0
    while i < len(mods):
        m = mods[i]
        if not isinstance(m, (nn.Conv1d, nn.Linear)):
            raise TypeError(f"unexpected layer {m!r} while folding")
        bn = mods[i + 1] if i + 1 < len(mods) and isinstance(mods[i + 1], nn.BatchNorm1d) else None
        out.append(fold(m, bn))  # type: ignore[arg-type]
        i += 2 if bn is not None else 1
        if i < len(mods) and isinstance(mods[i], nn.ReLU):
            i += 1
    return out


def _mlp(x: torch.Tensor, layers: list[Layer], relu_last: bool) -> torch.Tensor:
    for j, (wt, b) in enumerate(layers):
        x = torch.addmm(b, x, wt)
        if relu_last or j < len(layers) - 1:
            x = torch.relu_(x)
    return x


class FoldedPointNet:
    """Inference-only PointNetGPD: ``logits(points)`` with points (B, N, 3) float32."""

    def __init__(self, model: PointNetGPD, batch_size: int = 8) -> None:
        self.classes = model.classes
        self.batch_size = batch_size
        self.tnet_features = _fold_sequential(model.tnet.features) if model.tnet is not None else None
        self.tnet_head = _fold_sequential(model.tnet.head) if model.tnet is not None else None
        self.features = _fold_sequential(model.features)
        self.head = _fold_sequential(model.head)

    def _global(self, x: torch.Tensor, layers: list[Layer]) -> torch.Tensor:
        """Max-pooled per-point MLP features (B, 1024) of x (B, N, C)."""
        b, n, _ = x.shape
        h = _mlp(x.reshape(b * n, -1), layers, relu_last=True)
        return h.reshape(b, n, -1).amax(dim=1)

    def _chunk(self, pts: torch.Tensor) -> torch.Tensor:
        b, n, _ = pts.shape
        if self.tnet_features is not None and self.tnet_head is not None:
            t = _mlp(self._global(pts, self.tnet_features), self.tnet_head, relu_last=False)
            t = (t + torch.eye(3, dtype=t.dtype).reshape(1, 9)).reshape(b, 3, 3)
            # Training model computes (T @ p) then layer 1: fold T into layer 1's weights per candidate.
            w1t, b1 = self.features[0]
            w = torch.bmm(t.transpose(1, 2), w1t.expand(b, -1, -1))  # (B, 3, 64)
            h = torch.relu_(torch.baddbmm(b1, pts, w)).reshape(b * n, -1)
        else:
            w1t, b1 = self.features[0]
            h = torch.relu_(torch.addmm(b1, pts.reshape(b * n, 3), w1t))
        h = _mlp(h, self.features[1:], relu_last=True)
        g = h.reshape(b, n, -1).amax(dim=1)
        return _mlp(g, self.head, relu_last=False)

    def logits(self, points: torch.Tensor) -> torch.Tensor:
        if points.ndim != 3 or points.shape[2] != 3:
            raise ValueError(f"expected crops of shape (B, N, 3), got {tuple(points.shape)}")
        pts = points.float()
        with torch.inference_mode():
            outs = [self._chunk(pts[i : i + self.batch_size]) for i in range(0, len(pts), self.batch_size)]
            if not outs:
                return torch.zeros((0, self.classes))
            return torch.cat(outs)

    def probabilities(self, points: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self.logits(points), dim=1)


def set_threads(threads: int) -> None:
    """Torch intra-op threads (inter-op is fixed once the pool starts, so only set it if allowed)."""
    if torch.get_num_threads() != threads:
        torch.set_num_threads(threads)


# --- the fast engine: unique points only, pooled bias/ReLU, bf16 where the CPU has it ------------------


@dataclass(frozen=True)
class CpuSupport:
    """What this CPU offers for bf16 matrix products (read at run time; other machines differ)."""

    amx_bf16: bool
    avx512_bf16: bool

    @property
    def bf16(self) -> bool:
        return self.amx_bf16 or self.avx512_bf16

    def describe(self) -> str:
        names = [n for n, ok in (("AMX", self.amx_bf16), ("AVX512-BF16", self.avx512_bf16)) if ok]
        return "+".join(names) if names else f"{torch.backends.cpu.get_cpu_capability()}, no bf16 units"


def cpu_support() -> CpuSupport:
    """The CPU's bf16 units as torch (oneDNN) sees them; AMX needs the OS's permission, asked for here."""
    amx = bool(torch.cpu._is_amx_tile_supported()) and bool(torch.cpu._init_amx())
    return CpuSupport(amx_bf16=amx, avx512_bf16=bool(torch.cpu._is_avx512_bf16_supported()))


def choose_precision(requested: str, support: CpuSupport) -> str:
    """``auto`` -> bf16 where the CPU has bf16 units, else fp32; an explicit choice is kept (bf16 on a
    CPU without the units still runs, emulated and slowly: for tests and comparisons)."""
    if requested == "auto":
        return "bf16" if support.bf16 else "fp32"
    if requested not in ("fp32", "bf16"):
        raise ValueError(f"unknown precision {requested!r} (expected auto, fp32 or bf16)")
    return requested


def point_keys(points: np.ndarray) -> np.ndarray:
    """A 64-bit key per point of (B, N, 3) float32 crops, equal for equal coordinates (a collision
    of two distinct points only keeps a repeat: ``unique_rows`` compares the points' bytes)."""
    bits = points.view(np.uint32).astype(np.uint64)
    return bits[..., 0] * np.uint64(0x9E3779B97F4A7C15) + bits[..., 1] * np.uint64(0xC2B2AE3D27D4EB4F) + bits[..., 2]


def unique_rows(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per crop (B, N, 3): an order that puts each distinct point once first, and the count of
    them. Crops repeat points to fill N (``cell.grasping.crop.resample``), and a max pool does not
    change when a point is repeated, so the network needs each distinct point once. Exact: a row
    is dropped only when its 12 bytes equal those of the row sorted before it (equal bytes are
    equal coordinates; -0.0 beside 0.0 only keeps a repeat)."""
    b, n, _ = points.shape
    pts = np.ascontiguousarray(points, dtype=np.float32)
    rows = pts.view(np.dtype((np.void, 12))).reshape(b, n)  # a point as one 12-byte item
    key = point_keys(pts)
    # not a stable sort (4x faster at 1000 points): equal keys are copies of one point, so which
    # copy comes first changes no coordinate and the distinct points keep their key order
    order = np.argsort(key, axis=1)
    srt = np.take_along_axis(rows, order, axis=1)
    dup = np.zeros((b, n), dtype=bool)
    dup[:, 1:] = srt[:, 1:] == srt[:, :-1]
    first = np.argsort(dup, axis=1, kind="stable")  # distinct rows first, in sorted order
    return np.take_along_axis(order, first, axis=1), n - dup.sum(axis=1)


class PointNetEngine:
    """Inference-only PointNetGPD for scoring: the same logits as the training model (eval mode)
    with less work. Each crop's distinct points only (a repeated point cannot change a max pool),
    crops of similar sizes batched together and padded with their own points; the widest layer's
    bias and ReLU applied after the pool (max(relu(z + b)) = relu(max(z) + b), exactly, rounding
    included, as both are monotone); its matrix products in bf16 where the CPU has bf16 units
    (``precision``: fp32 | bf16), the pool, head and T-Net output in fp32.

    ``threads``: the groups of crops run on that many threads, each group's products on one
    (torch's own intra-op threads are set to 1 while the engine runs, then put back). A product's rounding
    depends on how torch splits it over threads, so a scorer on torch's threads gave other bits
    with 1 or 2 of them; here every group is computed the same way whatever the count, and the
    logits are equal bit for bit with 1, 2 or more threads (workers capped to fewer threads keep
    their rows). Two threads on their own groups were also 1.09x faster than torch's two threads
    on each product (bench frames, one process)."""

    def __init__(self, model: PointNetGPD, precision: str = "fp32", rows: int = 2048, threads: int = 1) -> None:
        if precision not in ("fp32", "bf16"):
            raise ValueError(f"unknown precision {precision!r} (expected fp32 or bf16)")
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.classes = model.classes
        self.precision = precision
        self.rows = rows
        self.threads = threads
        self.dtype = torch.bfloat16 if precision == "bf16" else torch.float32
        self.tnet = self._stack(model.tnet.features) if model.tnet is not None else None
        self.tnet_head = _fold_sequential(model.tnet.head) if model.tnet is not None else None
        self.features = self._stack(model.features)
        self.head = _fold_sequential(model.head)
        self.tally = [0, 0]  # crops and distinct points run so far (what a benchmark's floor counts)

    def _stack(self, seq: nn.Sequential) -> list[Layer]:
        layers = _fold_sequential(seq)
        # layer 1 (3 inputs) stays fp32: it is cheap and its input carries the geometry
        return [layers[0]] + [(w.to(self.dtype), b) for w, b in layers[1:]]

    def _pooled(self, h: torch.Tensor, layers: list[Layer], b: int, n: int) -> torch.Tensor:
        """(B, 1024) fp32 of the per-point MLP after layer 1: ``h`` (B*n, 64) fp32, ReLU'd."""
        (w2, b2), (w3, b3) = layers[1], layers[2]
        h = torch.relu_(torch.addmm(b2.to(self.dtype), h.to(self.dtype), w2))
        z = torch.mm(h, w3).reshape(b, n, -1).amax(dim=1).float()
        return torch.relu_(z + b3)

    def _chunk(self, pts: torch.Tensor) -> torch.Tensor:
        b, n, _ = pts.shape
        flat = pts.reshape(b * n, 3)
        w1t, b1 = self.features[0]
        if self.tnet is not None and self.tnet_head is not None:
            tw1, tb1 = self.tnet[0]
            g = self._pooled(torch.relu_(torch.addmm(tb1, flat, tw1)), self.tnet, b, n)
            t = _mlp(g, self.tnet_head, relu_last=False)
            t = (t + torch.eye(3, dtype=t.dtype).reshape(1, 9)).reshape(b, 3, 3)
            w = torch.bmm(t.transpose(1, 2), w1t.expand(b, -1, -1))  # T folded into layer 1, per crop
            h = torch.relu_(torch.baddbmm(b1, pts, w)).reshape(b * n, -1)
        else:
            h = torch.relu_(torch.addmm(b1, flat, w1t))
        return _mlp(self._pooled(h, self.features, b, n), self.head, relu_last=False)

    def batches(self, counts: np.ndarray) -> list[tuple[np.ndarray, int]]:
        """Crops grouped by size (fewest points first): (crop indices, padded point count) with
        at most ``rows`` points per group (one crop alone may exceed it)."""
        order = np.argsort(counts, kind="stable")
        out: list[tuple[np.ndarray, int]] = []
        start = 0
        while start < len(order):
            end = start + 1
            while end < len(order) and (end - start + 1) * int(counts[order[end]]) <= self.rows:
                end += 1
            out.append((order[start:end], int(counts[order[end - 1]])))
            start = end
        return out

    def logits(self, points: torch.Tensor | np.ndarray) -> torch.Tensor:
        return self._run(points, softmax=False)

    def _run(self, points: torch.Tensor | np.ndarray, softmax: bool) -> torch.Tensor:
        pts = np.ascontiguousarray(points, dtype=np.float32)
        if pts.ndim != 3 or pts.shape[2] != 3:
            raise ValueError(f"expected crops of shape (B, N, 3), got {tuple(pts.shape)}")
        out = torch.zeros((len(pts), self.classes))
        if len(pts) == 0:
            return out
        order, counts = unique_rows(pts)
        self.tally[0] += len(pts)
        self.tally[1] += int(counts.sum())

        def group(job: tuple[np.ndarray, int]) -> torch.Tensor:
            idx, n = job
            cols = np.arange(n)[None, :] % counts[idx][:, None]  # pad a crop with its own points
            sel = np.take_along_axis(order[idx], cols, axis=1)
            with torch.inference_mode():
                return self._chunk(torch.from_numpy(np.take_along_axis(pts[idx], sel[..., None], axis=1)))

        jobs = self.batches(counts)
        threads = min(self.threads, len(jobs))
        before = torch.get_num_threads()
        torch.set_num_threads(1)  # each product on one thread: the same bits for any count
        try:
            results = pool(threads, "pointnet").map(group, jobs) if threads > 1 else map(group, jobs)
            for (idx, _), logit in zip(jobs, results, strict=True):
                out[torch.from_numpy(idx)] = logit
            if softmax:  # still on one thread: the first op after a change of torch's count pays ~4 ms
                out = torch.softmax(out, dim=1)
        finally:
            torch.set_num_threads(before)  # torch's own count as it was, for whatever runs next
        return out

    def probabilities(self, points: torch.Tensor | np.ndarray) -> torch.Tensor:
        return self._run(points, softmax=True)
