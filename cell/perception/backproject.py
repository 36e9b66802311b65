"""Depth image -> world-frame points (pinhole back-projection, vectorised)."""

from __future__ import annotations

import numpy as np

from cell.types import CameraFrame, FloatArray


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
            f"depth image is {frame.depth.shape[1]}x{frame.depth.shape[0]} but the intrinsics say "
            f"{k.width}x{k.height}"
        )
    T = np.asarray(frame.T_world_camera, dtype=float)
    if box is None:
        pc, idx = depth_to_camera_points(frame.depth, k.fx, k.fy, k.cx, k.cy, max_depth)
        return transform_points(T, pc), idx
    lo, hi = np.asarray(box[0], dtype=float), np.asarray(box[1], dtype=float)
    flat = np.asarray(frame.depth, dtype=np.float64).reshape(-1)
    with np.errstate(invalid="ignore"):
        idx = np.flatnonzero((flat > 0.0) & (flat <= max_depth))  # NaN compares False
    zc = flat[idx]
    xc = ((idx % k.width) - k.cx) * zc / k.fx
    yc = ((idx // k.width) - k.cy) * zc / k.fy
    cam = [xc, yc, zc, idx]
    world: dict[int, FloatArray] = {}
    for i in (2, 0, 1):  # z first: the floor and far walls go at once
        c = T[i, 0] * cam[0] + T[i, 1] * cam[1] + T[i, 2] * cam[2] + T[i, 3]
        keep = (c >= lo[i]) & (c <= hi[i])
        cam = [a[keep] for a in cam]
        world = {j: a[keep] for j, a in world.items()}
        world[i] = c[keep]
    out = np.empty((len(cam[3]), 3))
    for i in range(3):
        out[:, i] = world[i]
    return out, cam[3]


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
