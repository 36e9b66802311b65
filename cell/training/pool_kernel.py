"""Argmax over the points of each crop, per channel, of (B, N, C) pre-activations, with numba.

torch's max-with-index over an axis runs several times slower than its amax (and than the
matrix product before it, in bf16): this loop keeps a running best per channel, the channel
axis innermost (contiguous, vectorised). bf16 values are compared through their bit patterns
(an order-preserving integer key), so no float copy of the (B, N, C) array is made. Ties go to
the first point, as ``torch.max`` does. Without numba, ``torch.max`` runs (same indices).
"""

from __future__ import annotations

import numpy as np
import torch

try:
    from numba import njit
except ImportError:  # numba is optional: torch.max is the reference
    njit = None


def _argmax_f32(h: np.ndarray) -> np.ndarray:
    b_n, n_n, c_n = h.shape
    out = np.zeros((b_n, c_n), dtype=np.int64)
    best = np.empty(c_n, dtype=np.float32)
    for b in range(b_n):
        best[:] = h[b, 0]
        idx = out[b]
        for n in range(1, n_n):
            row = h[b, n]
            for c in range(c_n):
                v = row[c]
                if v > best[c]:
                    best[c] = v
                    idx[c] = n
    return out


def _argmax_bf16(h: np.ndarray) -> np.ndarray:
    """``h``: int16 bit patterns of bfloat16 values."""
    b_n, n_n, c_n = h.shape
    out = np.zeros((b_n, c_n), dtype=np.int64)
    best = np.empty(c_n, dtype=np.int16)
    flip = np.int16(0x7FFF)
    zero = np.int16(0)
    for b in range(b_n):
        for c in range(c_n):
            v = h[b, 0, c]
            best[c] = v ^ flip if v < zero else v
        idx = out[b]
        for n in range(1, n_n):
            row = h[b, n]
            for c in range(c_n):
                v = row[c]
                key = v ^ flip if v < zero else v  # sign-magnitude -> two's-complement order
                if key > best[c]:
                    best[c] = key
                    idx[c] = n
    return out


def _scatter_pooled(
    x: np.ndarray, w: np.ndarray, idx: np.ndarray, g: np.ndarray, d_w: np.ndarray, d_x: np.ndarray
) -> None:
    """d_w[c] += g[b, c] * x[row]; d_x[row] += g[b, c] * w[c], row = b * N + idx[b, c]."""
    b_n, c_n = idx.shape
    n_n = x.shape[0] // b_n
    k_n = x.shape[1]
    for b in range(b_n):
        for c in range(c_n):
            r = b * n_n + idx[b, c]
            s = g[b, c]
            for k in range(k_n):
                d_w[c, k] += s * x[r, k]
                d_x[r, k] += s * w[c, k]


_f32 = njit(cache=True, nogil=True)(_argmax_f32) if njit is not None else None
_bf16 = njit(cache=True, nogil=True)(_argmax_bf16) if njit is not None else None
_scatter = njit(cache=True, nogil=True)(_scatter_pooled) if njit is not None else None


def argmax_points(h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(max over axis 1, its first index) of a (B, N, C) float32 or bfloat16 tensor."""
    if h.ndim != 3:
        raise ValueError(f"expected (B, N, C) pre-activations, got {tuple(h.shape)}")
    h = h.contiguous()
    if _f32 is None or _bf16 is None or h.dtype not in (torch.float32, torch.bfloat16):
        return h.max(dim=1)
    if h.dtype == torch.float32:
        idx = torch.from_numpy(_f32(h.numpy()))
    else:
        idx = torch.from_numpy(_bf16(h.view(torch.int16).numpy()))
    return torch.take_along_dim(h, idx[:, None, :], dim=1).squeeze(1), idx


def pooled_grads(
    x: torch.Tensor, weight: torch.Tensor, idx: torch.Tensor, g: torch.Tensor, d_x: torch.Tensor
) -> torch.Tensor:
    """The gradient through the pooled entries of ``h = x W^T`` (rows ``b * N + idx[b, c]``,
    upstream gradient ``g[b, c]``): returns its (C, K) share of dW and adds its share of dX to
    ``d_x`` (M, K) in place. All float32."""
    crops, channels = idx.shape
    n = x.shape[0] // crops
    if _scatter is not None:
        d_w = np.zeros((channels, x.shape[1]), dtype=np.float32)
        _scatter(
            x.contiguous().numpy(),
            weight.detach().contiguous().numpy(),
            idx.numpy(),
            g.contiguous().numpy(),
            d_w,
            d_x.numpy(),
        )
        return torch.from_numpy(d_w)
    rows = (idx + (torch.arange(crops) * n)[:, None]).reshape(-1)
    d_w = (g[:, :, None] * x[rows].view(crops, channels, -1)).sum(0)
    d_x.index_add_(0, rows, (g[:, :, None] * weight[None]).reshape(-1, x.shape[1]))
    return d_w
