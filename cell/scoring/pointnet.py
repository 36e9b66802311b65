"""PointNetGPD's grasp quality classifier (paper Sec. IV-B): a PointNet on the closing-area points.

Input: a batch of crops (B, N, 3) in the grasp frame. Architecture (PointNet classification
network): a 3x3 T-Net (shared MLP 64-128-1024, max pool, FC 512-256-9, plus identity), the
shared MLP 64-128-1024 with BatchNorm, a max pool over points, FC 512-256-C with BatchNorm.
With C = 2 that is 1,604,363 parameters. ``use_tnet=False`` drops the T-Net (803,081 fewer).
"""

from __future__ import annotations

import math

import torch
from torch import nn


def _pointwise(sizes: list[int]) -> nn.Sequential:
    """Shared per-point MLP as 1x1 convolutions, each followed by BatchNorm and ReLU."""
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Conv1d(a, b, 1), nn.BatchNorm1d(b), nn.ReLU()]
    return nn.Sequential(*layers)


def _head(sizes: list[int], out: int) -> nn.Sequential:
    """FC layers with BatchNorm + ReLU, then a plain linear output layer."""
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), nn.BatchNorm1d(b), nn.ReLU()]
    layers.append(nn.Linear(sizes[-1], out))
    return nn.Sequential(*layers)


class TNet3(nn.Module):
    """Predicts a 3x3 transform of the input points (identity + a learned residual)."""

    def __init__(self) -> None:
        super().__init__()
        self.features = _pointwise([3, 64, 128, 1024])
        self.head = _head([1024, 512, 256], 9)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # x: (B, 3, N)
        f = self.features(x).amax(dim=2)
        eye = torch.eye(3, device=x.device, dtype=x.dtype).reshape(1, 9)
        return (self.head(f) + eye).reshape(-1, 3, 3)


class PointNetGPD(nn.Module):
    def __init__(self, classes: int = 2, use_tnet: bool = True) -> None:
        super().__init__()
        if classes < 2:
            raise ValueError(f"classes must be >= 2, got {classes}")
        self.classes = classes
        self.use_tnet = use_tnet
        self.tnet = TNet3() if use_tnet else None
        self.features = _pointwise([3, 64, 128, 1024])
        self.head = _head([1024, 512, 256], classes)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """Logits (B, C) for crops ``points`` (B, N, 3)."""
        if points.ndim != 3 or points.shape[2] != 3:
            raise ValueError(f"expected crops of shape (B, N, 3), got {tuple(points.shape)}")
        x = points.transpose(1, 2)  # (B, 3, N)
        if self.tnet is not None:
            x = torch.bmm(self.tnet(x), x)  # rotate the points: T @ p for every point
        return self.head(self.features(x).amax(dim=2))


def gaussian_init(model: nn.Module, seed: int | None = None) -> None:
    """Zero-mean Gaussian weights (the paper), scaled by fan-in so deep stacks stay stable."""
    gen = None
    if seed is not None:
        gen = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, (nn.Conv1d, nn.Conv2d, nn.Linear)):
            fan_in = m.weight[0].numel()
            with torch.no_grad():
                m.weight.normal_(0.0, math.sqrt(2.0 / fan_in), generator=gen)
                if m.bias is not None:
                    m.bias.zero_()
    # The T-Net starts as the identity transform: a zero residual.
    if isinstance(model, PointNetGPD) and model.tnet is not None:
        last = model.tnet.head[-1]
        assert isinstance(last, nn.Linear)
        with torch.no_grad():
            last.weight.zero_()
            last.bias.zero_()


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
