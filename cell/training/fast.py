"""The fast training step of PointNetGPD: the same parameters, another way to compute them.

``PointNetGPD`` (cell/scoring/pointnet.py, the shipped state-dict layout) runs its per-point MLPs
as 1x1 conv1d over (B, C, N). Here the same modules' parameters run channels-last, as matrix
products over (B*N, C) rows, with BatchNorm over the same (B*N) rows (the statistics conv1d's
BatchNorm1d takes over batch and points), so the model, its state dict and its optimizer state
are those of ``PointNetGPD``: a checkpoint or weights file does not know which step wrote it.

The widest layer of each per-point stack (128 -> 1024, then BatchNorm, ReLU and the max pool over
points) is one autograd function, ``PooledBatchNormLinear``, that never forms the (B*N, 1024)
gradient: BatchNorm's batch mean and variance are linear and quadratic in the layer input X, so
they come from X's column sums and Gram matrix (128 x 128); BatchNorm + ReLU is monotone per
channel (increasing where its scale is positive), so the pool of the activations is the
BatchNorm + ReLU of each crop's max (or min) pre-activation; and the backward pass is the
gradient through the pooled entries (one point per crop and channel) plus the gradient through
the batch statistics, which for W and X is again a 128 x 128 / 128 x 1024 product. That leaves
one (B*N, 128) x (128, 1024) product (the forward) for the widest layer, of the three a plain
step runs (forward, weight gradient, input gradient), and none of its BatchNorm passes over
(B*N, 1024) values.

``precision``: ``fp32`` or ``bf16`` (the matrix products of the per-point stacks in bfloat16 with
fp32 accumulation, statistics, pool, head and loss in fp32); ``auto`` picks bf16 where the CPU
has bf16 units (cell.scoring.inference.cpu_support), fp32 otherwise.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from cell.scoring.pointnet import PointNetGPD
from cell.training.pool_kernel import mm_argmax_points, pooled_grads

PRECISIONS = ("auto", "fp32", "bf16")


def resolve_precision(requested: str) -> str:
    """``auto`` -> bf16 on a CPU with bf16 units, else fp32; fp32 / bf16 are kept as asked."""
    from cell.scoring.inference import choose_precision, cpu_support

    if requested not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {requested!r}")
    return choose_precision(requested, cpu_support())


class PooledBatchNormLinear(torch.autograd.Function):
    """max over points of relu(bn(x @ W^T + b)) per crop, BatchNorm in training mode.

    x: (B*N, K) rows of B crops of N points; returns (pooled (B, C), batch mean (C), biased
    batch variance (C)). The mean and variance are returned for the running statistics only
    (no gradient flows through those outputs)."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        x: torch.Tensor,
        weight: torch.Tensor,
        bias: torch.Tensor,
        gamma: torch.Tensor,
        beta: torch.Tensor,
        crops: int,
        eps: float,
        dtype: torch.dtype,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        m, k = x.shape
        mean_x = x.mean(0)
        xc = x - mean_x
        cov_x = ((xc.t() @ xc) / m).double()  # (K, K), biased, of centred rows (no cancellation)
        mean_x = mean_x.double()
        w64 = weight.double()
        mean = (w64 @ mean_x + bias.double()).float()  # batch statistics of h = x W^T + b
        var = ((w64 @ cov_x) * w64).sum(1).clamp_min(0.0).float()
        inv = torch.rsqrt(var + eps)
        scale = gamma * inv  # per channel; bn(h) = scale * h + shift
        sign = torch.where(scale >= 0, 1.0, -1.0)  # pool the max of sign * h: min where scale < 0
        ws = (weight * sign[:, None]).to(dtype)
        top, idx = mm_argmax_points(x.to(dtype), ws.t(), crops)  # of (B, N, C) = x ws^T, without the bias
        ext = sign * top.float() + bias  # (B, C): the pre-activation each crop pools, per channel
        z = scale * (ext - mean) + beta
        out = torch.relu(z)
        ctx.save_for_backward(x, weight, bias, gamma, mean_x, cov_x, mean, inv, ext, idx, z)
        return out, mean, var

    @staticmethod
    def backward(ctx: Any, g: torch.Tensor, *_: Any) -> tuple[Any, ...]:  # type: ignore[override]
        x, weight, bias, gamma, mean_x, cov_x, mean, inv, ext, idx, z = ctx.saved_tensors
        m = x.shape[0]
        gz = g * (z > 0)  # through the ReLU at the pooled entries, (B, C)
        xhat = (ext - mean) * inv  # normalised pooled values
        d_beta = gz.sum(0)
        d_gamma = (gz * xhat).sum(0)
        # BatchNorm's backward over all M rows, of which only the pooled ones have an upstream
        # gradient gy: dh = s * (gy - mean(gy) - xhat * mean(gy * xhat)), s = gamma * inv,
        # = sparse(s * gy) + a + c * h, with per-channel a and c (xhat = (h - mean) * inv)
        s = gamma * inv
        c = (-s * inv * d_gamma / m).double()
        a = (-s * d_beta / m).double() - c * mean.double()
        sparse = s * gz  # (B, C), at rows idx of each crop
        w64, b64 = weight.double(), bias.double()
        sum_x = mean_x * m
        gram = (cov_x + torch.outer(mean_x, mean_x)) * m  # X^T X
        # dX = dh W = sparse rows + X (W^T diag(c) W) + (a + c b) W
        wc = ((w64.t() * c) @ w64).float()
        d_x = torch.addmm(((a + c * b64) @ w64).float(), x, wc)
        # dW = dh^T X = sparse^T X + a sum(X) + c * (h^T X), h^T X = W X^T X + b sum(X)
        d_w = pooled_grads(x, weight, idx, sparse, d_x).double()  # and d_x += its sparse rows
        d_w += torch.outer(a, sum_x) + c[:, None] * (w64 @ gram + torch.outer(b64, sum_x))
        d_b = sparse.sum(0).double() + m * a + c * (mean.double() * m)
        return d_x, d_w.float(), d_b.float(), d_gamma, d_beta, None, None, None


def _layers(seq: nn.Sequential) -> list[tuple[nn.Conv1d, nn.BatchNorm1d]]:
    mods = list(seq)
    out = []
    for i in range(0, len(mods), 3):
        conv, bn = mods[i], mods[i + 1]
        assert isinstance(conv, nn.Conv1d) and isinstance(bn, nn.BatchNorm1d)
        out.append((conv, bn))
    return out


def _bn(x: torch.Tensor, bn: nn.BatchNorm1d, training: bool) -> torch.Tensor:
    if training and bn.num_batches_tracked is not None:
        bn.num_batches_tracked.add_(1)  # what nn.BatchNorm1d counts (state dicts stay equal)
    return F.batch_norm(x, bn.running_mean, bn.running_var, bn.weight, bn.bias, training, bn.momentum, bn.eps)


def _update_running(bn: nn.BatchNorm1d, mean: torch.Tensor, var: torch.Tensor, m: int) -> None:
    """nn.BatchNorm1d's running-statistics update (unbiased variance) from a batch's statistics."""
    assert bn.running_mean is not None and bn.running_var is not None and bn.momentum is not None
    with torch.no_grad():
        bn.running_mean.mul_(1 - bn.momentum).add_(bn.momentum * mean)
        bn.running_var.mul_(1 - bn.momentum).add_(bn.momentum * var * m / max(m - 1, 1))
    if bn.num_batches_tracked is not None:
        bn.num_batches_tracked.add_(1)


def pointwise_pooled(
    x: torch.Tensor, seq: nn.Sequential, crops: int, dtype: torch.dtype, training: bool
) -> torch.Tensor:
    """Global feature (B, C) of a per-point stack on rows x (B*N, 3): linear layers over rows,
    the widest one fused with its BatchNorm, ReLU and the max pool (training) or folded (eval)."""
    layers = _layers(seq)
    for conv, bn in layers[:-1]:
        w = conv.weight.squeeze(-1)
        h = torch.addmm(conv.bias.to(dtype), x.to(dtype), w.t().to(dtype)).float()
        x = torch.relu(_bn(h, bn, training))
    conv, bn = layers[-1]
    w = conv.weight.squeeze(-1)
    if not training:
        h = torch.addmm(conv.bias.to(dtype), x.to(dtype), w.t().to(dtype)).float()
        return torch.relu(_bn(h, bn, False)).view(crops, -1, w.shape[0]).amax(1)
    out, mean, var = PooledBatchNormLinear.apply(x, w, conv.bias, bn.weight, bn.bias, crops, bn.eps, dtype)
    _update_running(bn, mean.detach(), var.detach(), x.shape[0])
    return out


def fast_forward(model: PointNetGPD, points: torch.Tensor, precision: str = "fp32") -> torch.Tensor:
    """Logits (B, C) of ``model`` on crops (B, N, 3): what ``model(points)`` computes (train or
    eval mode, updating the same BatchNorm running statistics), channels-last."""
    if precision not in ("fp32", "bf16"):
        raise ValueError(f"precision must be fp32 or bf16 here, got {precision!r}")
    if points.ndim != 3 or points.shape[2] != 3:
        raise ValueError(f"expected crops of shape (B, N, 3), got {tuple(points.shape)}")
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    b, n, _ = points.shape
    training = model.training
    x = points
    if model.tnet is not None:
        f = pointwise_pooled(x.reshape(b * n, 3), model.tnet.features, b, dtype, training)
        eye = torch.eye(3, dtype=f.dtype).reshape(1, 9)
        t = (model.tnet.head(f) + eye).reshape(b, 3, 3)
        x = torch.bmm(x, t.transpose(1, 2))  # T @ p for every point, as rows
    f = pointwise_pooled(x.reshape(b * n, 3), model.features, b, dtype, training)
    return model.head(f)
