"""THE closing-area crop: used identically by dataset generation and by inference.

(The official PointNetGPD code crops training points around the grasp centre and inference
points from the hand bottom; that mismatch is avoided by having one function.)
"""

from __future__ import annotations

import numpy as np

from cell.grasping.hand import HandGeometry
from robots.types import FloatArray


def to_grasp_frame(points_world: FloatArray, T_world_grasp: FloatArray) -> FloatArray:
    R, t = T_world_grasp[:3, :3], T_world_grasp[:3, 3]
    return (points_world - t) @ R


def closing_area_mask(points_grasp: FloatArray, hand: HandGeometry, width: float | None = None) -> np.ndarray:
    w = hand.max_width if width is None else width
    x, y, z = points_grasp[:, 0], points_grasp[:, 1], points_grasp[:, 2]
    return (x >= 0.0) & (x <= hand.finger_length) & (np.abs(y) <= 0.5 * w) & (np.abs(z) <= 0.5 * hand.finger_width)


def crop_closing_area(
    points_world: FloatArray, T_world_grasp: FloatArray, hand: HandGeometry, width: float | None = None
) -> FloatArray:
    """Points inside the closing area, in the grasp frame (K x 3)."""
    pg = to_grasp_frame(np.asarray(points_world, dtype=float), T_world_grasp)
    return pg[closing_area_mask(pg, hand, width)]


def resample(points: FloatArray, n: int, rng: np.random.Generator) -> FloatArray:
    """Exactly ``n`` points: a random subset, or all points plus random repeats."""
    k = len(points)
    if k == 0:
        raise ValueError("cannot resample an empty crop")
    if k >= n:
        idx = rng.choice(k, size=n, replace=False)
    else:
        idx = np.concatenate([np.arange(k), rng.choice(k, size=n - k, replace=True)])
    return points[idx]


def resample_many(crops: list[FloatArray], n: int, rng: np.random.Generator) -> FloatArray:
    """``resample(c, n, rng)`` of each crop in turn (B x n x 3), from the same draws of ``rng``.
    The repeats of a run of crops smaller than ``n`` come from one call: integers with a bound per
    element consume the generator as one call per crop does (tests/test_crop.py)."""
    out = np.empty((len(crops), n, 3))
    ks = np.array([len(c) for c in crops], dtype=np.int64)
    if np.any(ks == 0):
        raise ValueError("cannot resample an empty crop")
    i = 0
    while i < len(crops):
        if ks[i] >= n:
            out[i] = resample(crops[i], n, rng)
            i += 1
            continue
        j = i
        while j < len(crops) and ks[j] < n:
            j += 1
        run = ks[i:j]
        cols = np.broadcast_to(np.arange(n), (j - i, n))
        repeat = cols >= run[:, None]
        idx = np.where(repeat, 0, cols)
        idx[repeat] = rng.integers(0, np.repeat(run, n - run))  # row by row: each crop's draws in order
        start = np.concatenate([[0], np.cumsum(run)[:-1]])
        out[i:j] = np.concatenate(crops[i:j])[idx + start[:, None]]
        i = j
    return out


def grasp_crop(
    points_world: FloatArray,
    T_world_grasp: FloatArray,
    hand: HandGeometry,
    n_points: int,
    rng: np.random.Generator,
    *,
    min_points: int = 50,
    width: float | None = None,
) -> FloatArray | None:
    """The network input for one grasp (n_points x 3, float32), or None below ``min_points``."""
    crop = crop_closing_area(points_world, T_world_grasp, hand, width)
    if len(crop) < min_points:
        return None
    return resample(crop, n_points, rng).astype(np.float32)
