"""The GPD baseline (ten Pas et al. 2017) on the same crops: grasp images + a LeNet-style CNN.

Grasp images are 60 x 60 projections of the closing-area points (grasp frame) along the three
hand axes; each projection has an occupancy channel and three averaged-normal channels.
- 12 channels: all three projections x (occupancy, nx, ny, nz).
- 3 channels: the averaged normals of the projection along the hand's z axis (the view of the
  approach-closing plane), as in PointNetGPD's GPD baseline.
Crops carry no normals, so they are estimated from the crop itself (PCA over k neighbours,
oriented away from the crop centroid); the dataset and inference images are built the same way.

The CNN is GPD's Caffe LeNet: conv 20@5x5, max-pool 2, conv 50@5x5, max-pool 2, FC 500, ReLU,
[dropout 0.5], FC C. Parameters: 3,628,072 (3 ch) and 3,632,572 (12 ch) for C = 2 (the paper
lists 3.63 M and 3.64 M).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn

from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry

IMAGE_SIZE = 60


def crop_normals(points: np.ndarray, k: int = 10) -> np.ndarray:
    """Unit normals (P x 3) of a crop by PCA over each point's k nearest neighbours."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 3:
        return np.tile(np.array([0.0, 0.0, 1.0]), (len(p), 1))
    k = min(k, len(p))
    _, idx = cKDTree(p).query(p, k=k)
    nb = p[idx]  # (P, k, 3)
    d = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("pki,pkj->pij", d, d)
    _, vecs = np.linalg.eigh(cov)
    n = vecs[:, :, 0]  # eigenvector of the smallest eigenvalue
    flip = np.einsum("pi,pi->p", n, p - p.mean(axis=0)) < 0
    n[flip] *= -1.0
    return n


def _projection(
    u: np.ndarray, v: np.ndarray, normals: np.ndarray, u_range: tuple[float, float], v_range: tuple[float, float]
) -> np.ndarray:
    """(4, S, S): normalised occupancy and averaged normals of points at pixel coords (u, v)."""
    s = IMAGE_SIZE
    iu = np.clip(((u - u_range[0]) / (u_range[1] - u_range[0]) * s).astype(int), 0, s - 1)
    iv = np.clip(((v - v_range[0]) / (v_range[1] - v_range[0]) * s).astype(int), 0, s - 1)
    flat = iu * s + iv
    count = np.bincount(flat, minlength=s * s).astype(np.float64)
    out = np.zeros((4, s * s), dtype=np.float64)
    occupied = count > 0
    out[0] = count / max(count.max(), 1.0)
    for c in range(3):
        acc = np.bincount(flat, weights=normals[:, c], minlength=s * s)
        out[c + 1, occupied] = acc[occupied] / count[occupied]
    return out.reshape(4, s, s)


def grasp_image(points: np.ndarray, channels: int, hand: HandGeometry = ROBOTIQ_2F85) -> np.ndarray:
    """GPD grasp image (channels x 60 x 60, float32) of one crop in the grasp frame."""
    if channels not in (3, 12):
        raise ValueError(f"GPD images have 3 or 12 channels, got {channels}")
    p = np.asarray(points, dtype=np.float64)
    if len(p) == 0:
        return np.zeros((channels, IMAGE_SIZE, IMAGE_SIZE), dtype=np.float32)
    n = crop_normals(p)
    xr = (0.0, hand.finger_length)
    yr = (-0.5 * hand.max_width, 0.5 * hand.max_width)
    zr = (-0.5 * hand.finger_width, 0.5 * hand.finger_width)
    along_z = _projection(p[:, 0], p[:, 1], n, xr, yr)
    if channels == 3:
        return along_z[1:].astype(np.float32)
    along_y = _projection(p[:, 0], p[:, 2], n, xr, zr)
    along_x = _projection(p[:, 1], p[:, 2], n, yr, zr)
    return np.concatenate([along_z, along_y, along_x]).astype(np.float32)


def grasp_images(crops: np.ndarray, channels: int, hand: HandGeometry = ROBOTIQ_2F85) -> np.ndarray:
    """Images (M, channels, 60, 60) of a batch of crops (M, P, 3)."""
    out = np.empty((len(crops), channels, IMAGE_SIZE, IMAGE_SIZE), dtype=np.float32)
    for i, c in enumerate(crops):
        out[i] = grasp_image(c, channels, hand)
    return out


class GPDNet(nn.Module):
    def __init__(self, channels: int = 12, classes: int = 2, dropout: bool = False) -> None:
        super().__init__()
        if channels not in (3, 12):
            raise ValueError(f"GPD images have 3 or 12 channels, got {channels}")
        self.channels = channels
        self.classes = classes
        self.features = nn.Sequential(
            nn.Conv2d(channels, 20, 5), nn.MaxPool2d(2), nn.Conv2d(20, 50, 5), nn.MaxPool2d(2)
        )
        flat = 50 * 12 * 12  # 60 -> 56 -> 28 -> 24 -> 12
        layers: list[nn.Module] = [nn.Flatten(), nn.Linear(flat, 500), nn.ReLU()]
        if dropout:
            layers.append(nn.Dropout(0.5))
        layers.append(nn.Linear(500, classes))
        self.head = nn.Sequential(*layers)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Logits (B, C) for images (B, channels, 60, 60)."""
        if images.ndim != 4 or images.shape[1:] != (self.channels, IMAGE_SIZE, IMAGE_SIZE):
            raise ValueError(
                f"expected images (B, {self.channels}, {IMAGE_SIZE}, {IMAGE_SIZE}), got {tuple(images.shape)}"
            )
        return self.head(self.features(images))
