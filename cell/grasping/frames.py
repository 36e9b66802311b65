"""Rotation helpers: grasp frames built from orthonormal axes (never from hand-made quaternions)."""

from __future__ import annotations

import numpy as np

from robots.types import FloatArray


def rotation_from_axes(x: FloatArray, y: FloatArray) -> FloatArray:
    """Right-handed rotation(s) with first column along ``x`` and second along ``y``.

    ``x`` and ``y`` are (3,) or (M, 3); ``y`` is made orthogonal to ``x`` (Gram-Schmidt) and
    z = x cross y, so the result has det = +1. Returns (3, 3) or (M, 3, 3)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    single = x.ndim == 1
    x, y = np.atleast_2d(x), np.atleast_2d(y)
    x = x / np.linalg.norm(x, axis=1, keepdims=True)
    y = y - np.sum(x * y, axis=1, keepdims=True) * x
    ny = np.linalg.norm(y, axis=1, keepdims=True)
    if np.any(ny < 1e-9):
        raise ValueError("rotation_from_axes: y is parallel to x")
    y = y / ny
    z = np.cross(x, y)
    R = np.stack([x, y, z], axis=2)
    return R[0] if single else R


def rot_x(angle: float) -> FloatArray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_z(angle: float) -> FloatArray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose(R: FloatArray, t: FloatArray) -> FloatArray:
    """4x4 transform(s) from rotation(s) (3,3)/(M,3,3) and translation(s) (3,)/(M,3)."""
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def is_rotation(R: FloatArray, tol: float = 1e-6) -> bool:
    R = np.asarray(R, dtype=float)
    eye = np.eye(3)
    ortho = np.allclose(np.swapaxes(R, -1, -2) @ R, eye, atol=tol)
    return bool(ortho and np.allclose(np.linalg.det(R), 1.0, atol=tol))
