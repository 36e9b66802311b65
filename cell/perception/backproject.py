"""Depth image -> world-frame points (pinhole back-projection, vectorised)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from robots.types import CameraFrame, FloatArray


def depth_to_camera_points(
    depth: np.ndarray, fx: float, fy: float, cx: float, cy: float, max_depth: float = np.inf
) -> tuple[FloatArray, np.ndarray]:
    """Points in the optical frame (x right, y down, z forward) for every valid pixel.

    Returns (N x 3 points, N flat pixel indices). NaN, inf, <= 0 and > max_depth are dropped."""
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth must be an H x W image, got shape {d.shape}")
    h, w = d.shape
    flat = d.reshape(-1)
    valid = np.isfinite(flat) & (flat > 0.0) & (flat <= max_depth)
    idx = np.flatnonzero(valid)
    z = flat[idx]
    u = (idx % w).astype(np.float64)
    v = (idx // w).astype(np.float64)
    pts = np.empty((len(idx), 3))
    pts[:, 0] = (u - cx) * z / fx
    pts[:, 1] = (v - cy) * z / fy
    pts[:, 2] = z
    return pts, idx


def frame_to_world_points(
    frame: CameraFrame, max_depth: float = np.inf, box: tuple[FloatArray, FloatArray] | None = None
) -> tuple[FloatArray, np.ndarray]:
    """World-frame points of a frame's valid pixels and their flat pixel indices.

    With ``box`` = (lo, hi) only the points inside that world box come back (cropped while
    transforming, one coordinate at a time: most pixels of a cell camera are outside it)."""
    k = frame.intrinsics
    if frame.depth.shape != (k.height, k.width):
        raise ValueError(
            f"depth image is {frame.depth.shape[1]}x{frame.depth.shape[0]} but the intrinsics say {k.width}x{k.height}"
        )
    T = np.asarray(frame.T_world_camera, dtype=float)
    if box is None:
        pc, idx = depth_to_camera_points(frame.depth, k.fx, k.fy, k.cx, k.cy, max_depth)
        return transform_points(T, pc), idx
    lo, hi = np.asarray(box[0], dtype=float), np.asarray(box[1], dtype=float)
    rx, ry = _rays(k.width, k.height, k.fx, k.fy, k.cx, k.cy)
    z = np.asarray(frame.depth, dtype=np.float64).reshape(-1)
    # world z of every pixel from its ray and depth first: the floor and far walls go at once
    wz = (T[2, 0] * rx + T[2, 1] * ry + T[2, 2]) * z + T[2, 3]
    with np.errstate(invalid="ignore"):  # NaN depth compares False
        idx = np.flatnonzero((z > 0.0) & (z <= max_depth) & (wz >= lo[2]) & (wz <= hi[2]))
    zc = z[idx]
    xc, yc = rx[idx] * zc, ry[idx] * zc
    out = np.empty((len(idx), 3))
    out[:, 2] = wz[idx]
    for i in (0, 1):
        out[:, i] = T[i, 0] * xc + T[i, 1] * yc + T[i, 2] * zc + T[i, 3]
    # x and y per column (z was cropped above): np.all over a row of 3 costs 4x as much
    x, y = out[:, 0], out[:, 1]
    keep = np.flatnonzero((x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]))
    return out[keep], idx[keep]


@lru_cache(maxsize=8)
def _rays(width: int, height: int, fx: float, fy: float, cx: float, cy: float) -> tuple[FloatArray, FloatArray]:
    """Per-pixel (x/z, y/z) of the optical rays, flattened (cached per camera model)."""
    u = np.tile(np.arange(width, dtype=np.float64), height)
    v = np.repeat(np.arange(height, dtype=np.float64), width)
    rx, ry = (u - cx) / fx, (v - cy) / fy
    rx.setflags(write=False)
    ry.setflags(write=False)
    return rx, ry


def transform_points(T: FloatArray, pts: FloatArray) -> FloatArray:
    """T applied to N x 3 points, element-wise: an (N, 3) x (3, 3) BLAS call spawns threads that
    fight other processes on a small machine (measured 10x slower under load)."""
    out = np.empty_like(pts)
    for i in range(3):
        out[:, i] = T[i, 0] * pts[:, 0] + T[i, 1] * pts[:, 1] + T[i, 2] * pts[:, 2] + T[i, 3]
    return out


def crop_box(points: FloatArray, lo: FloatArray, hi: FloatArray) -> np.ndarray:
    """Mask of the points inside the axis-aligned box [lo, hi]."""
    return np.all((points >= np.asarray(lo)) & (points <= np.asarray(hi)), axis=1)
