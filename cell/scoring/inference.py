"""Fast CPU inference for PointNetGPD: BatchNorm folded into the layers, plain matrix products.

The 1x1 convolutions of PointNet are a matrix product over all points of all candidates at
once ((B*N) x C_in by C_in x C_out); doing that with folded weights avoids the BatchNorm passes
and the conv1d overheads. Candidates go through in chunks so the (B*N) x 1024 activations stay
small (a few candidates per chunk keep them in cache: measured 2.5 ms/candidate at 1000 points
with chunks of 4-8 vs 6.6 ms with 64 on 2 cores). Outputs equal the training model's in eval mode (to float rounding).
"""

from __future__ import annotations

import torch
from torch import nn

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
