"""Where the camera has seen free space: a finger may only go where some view looked through.

A single view sees an object's near side; behind it lies a shadow the cloud says nothing about.
The collision check passes a finger placed in that shadow (no points there), yet the object may
go on there: the grasp then spans more than the stroke, or the finger lands on the object and
pushes it. A point of space is *seen free* when a view's ray passed it and hit something farther
away (the measured depth at its pixel lies beyond it). A candidate is kept only when each finger's
inner face was seen free over at least a configured fraction of it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cell.grasping.hand import HandGeometry
from cell.types import DepthView
from robots.types import FloatArray


def seen_free(points: FloatArray, views: Sequence[DepthView], tolerance: float) -> np.ndarray:
    """(N,) bool: which world ``points`` some view saw through, i.e. its depth at the point's
    pixel exceeds the point's own depth by more than ``tolerance``. A pixel outside the image, no
    return, a non-finite value or a point behind the camera is not evidence of free space."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    free = np.zeros(len(pts), dtype=bool)
    for v in views:
        R, t = v.T_world_camera[:3, :3], v.T_world_camera[:3, 3]
        pc = (pts - t) @ R  # world -> optical frame (R orthonormal)
        z = pc[:, 2]
        h, w = v.depth.shape
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.rint(v.fx * pc[:, 0] / z + v.cx)
            r = np.rint(v.fy * pc[:, 1] / z + v.cy)
        inside = np.isfinite(z) & (z > 0) & (u >= 0) & (u < w) & (r >= 0) & (r < h)
        idx = np.flatnonzero(inside)
        measured = v.depth[r[idx].astype(np.int64), u[idx].astype(np.int64)].astype(float)
        with np.errstate(invalid="ignore"):  # NaN depth compares False: not free
            through = np.isfinite(measured) & (measured > 0) & (measured > z[idx] + tolerance)
        free[idx[through]] = True
    return free


def finger_face_points(hand: HandGeometry, rows: int = 4, cols: int = 3) -> FloatArray:
    """(2, rows * cols, 3) points on the two fingers' inner faces in the grasp frame (finger
    -y first, then +y), 1 mm outside the closing area: from near the hand bottom to near the
    fingertip along x, across the pad along z."""
    xs = np.linspace(0.15, 0.9, rows) * hand.finger_length
    zs = np.linspace(-0.4, 0.4, cols) * hand.finger_width
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    y = 0.5 * hand.max_width + 0.001
    face = np.stack([X.ravel(), np.zeros(X.size), Z.ravel()], axis=1)
    out = np.stack([face, face])
    out[0, :, 1], out[1, :, 1] = -y, y
    return out


def closing_gap_fractions(
    Ts: FloatArray,
    near: FloatArray,
    views: Sequence[DepthView],
    hand: HandGeometry,
    tolerance: float,
    *,
    rows: int = 4,
    cols: int = 3,
    steps: int = 3,
) -> FloatArray:
    """(M, 2): for each grasp pose, the fraction of each pad's way in that some view saw free. The
    way in of the -y finger runs from the open finger (y = -max_width / 2) to ``near[m, 0]`` (the
    observed points' lowest y between the fingers), of the +y finger from ``near[m, 1]`` (their
    highest y) to +max_width / 2: ``steps`` planes between, each on the pad's grid (``rows`` along
    the finger, ``cols`` across it). A way in under 2 mm counts as seen (nothing fits there)."""
    Ts = np.asarray(Ts, dtype=float).reshape(-1, 4, 4)
    near = np.asarray(near, dtype=float).reshape(-1, 2)
    half = 0.5 * hand.max_width
    xs = np.linspace(0.15, 0.9, rows) * hand.finger_length
    zs = np.linspace(-0.4, 0.4, cols) * hand.finger_width
    f = (np.arange(steps) + 0.5) / steps  # the planes, as fractions of the way in
    open_lo, open_hi = np.full(len(near), -half), np.full(len(near), half)
    ends = np.stack([np.stack([open_lo, near[:, 0]], 1), np.stack([near[:, 1], open_hi], 1)], 1)  # (M, 2, 2)
    ys = ends[..., :1] + (ends[..., 1:] - ends[..., :1]) * f  # (M, 2, steps)
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    M, K = len(Ts), steps * X.size
    local = np.zeros((M, 2, steps, X.size, 3))
    local[..., 0] = X.ravel()
    local[..., 2] = Z.ravel()
    local[..., 1] = ys[..., None]
    world = np.einsum("mij,mfkj->mfki", Ts[:, :3, :3], local.reshape(M, 2, K, 3)) + Ts[:, None, None, :3, 3]
    free = seen_free(world.reshape(-1, 3), views, tolerance).reshape(M, 2, K).mean(axis=2)
    short = (ends[..., 1] - ends[..., 0]) < 0.002
    return np.where(short, 1.0, free)


def seen_finger_fractions(
    Ts: FloatArray, views: Sequence[DepthView], hand: HandGeometry, tolerance: float
) -> FloatArray:
    """(M, 2): for each grasp pose in ``Ts`` (M x 4 x 4), the fraction of each finger's inner
    face that some view saw free."""
    Ts = np.asarray(Ts, dtype=float).reshape(-1, 4, 4)
    face = finger_face_points(hand)  # (2, K, 3)
    world = np.einsum("mij,fkj->mfki", Ts[:, :3, :3], face) + Ts[:, None, None, :3, 3]
    free = seen_free(world.reshape(-1, 3), views, tolerance).reshape(len(Ts), 2, -1)
    return free.mean(axis=2)
