"""Nominal forward kinematics of UR arms from Universal Robots' published DH parameters.

Vectorised over samples so that every servoJ target of a trajectory can be checked against the
workspace box before motion. Frames are the controller's: ``base`` (as on the teach pendant) and
the tool flange (``tool0``, z out of the flange). The factory calibration of a real arm shifts the
TCP by up to a few millimetres from this nominal model; keep the workspace box that much inside.
"""

from __future__ import annotations

import numpy as np

from robots.types import FloatArray

# model -> (d, a, alpha), metres / radians, standard DH (Rz(theta) Tz(d) Tx(a) Rx(alpha))
DH_PARAMS: dict[str, tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]] = {
    "ur5": (
        (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823),
        (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0),
        (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0),
    ),
    "ur5e": (
        (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
        (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
        (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0),
    ),
}

# tool0 -> the project's TCP frame (x = approach = tool0 z, y = closing = tool0 x, z = tool0 y),
# the same convention as the composed URDF's ``tcp`` link (robots/description.py)
R_TOOL0_TCP = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def flange_poses(q: FloatArray, model: str = "ur5e") -> FloatArray:
    """(N, 4, 4) poses of tool0 in the base frame for joint positions (N, 6) (or (6,) -> (4, 4))."""
    if model not in DH_PARAMS:
        raise ValueError(f"unknown UR model {model!r}; known: {', '.join(DH_PARAMS)}")
    qa = np.atleast_2d(np.asarray(q, dtype=float))
    d, a, alpha = DH_PARAMS[model]
    n = qa.shape[0]
    T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    for i in range(6):
        ct, st = np.cos(qa[:, i]), np.sin(qa[:, i])
        ca, sa = np.cos(alpha[i]), np.sin(alpha[i])
        A = np.zeros((n, 4, 4))
        A[:, 0, 0], A[:, 0, 1], A[:, 0, 2], A[:, 0, 3] = ct, -st * ca, st * sa, a[i] * ct
        A[:, 1, 0], A[:, 1, 1], A[:, 1, 2], A[:, 1, 3] = st, ct * ca, -ct * sa, a[i] * st
        A[:, 2, 1], A[:, 2, 2], A[:, 2, 3] = sa, ca, d[i]
        A[:, 3, 3] = 1.0
        T = T @ A
    return T[0] if np.ndim(q) == 1 else T


def tcp_poses(q: FloatArray, model: str = "ur5e", tcp_offset: float = 0.1503) -> FloatArray:
    """Poses of the TCP (``tcp_offset`` along tool0's z, project TCP axes) in the base frame."""
    F = flange_poses(q, model)
    T_tool0_tcp = np.eye(4)
    T_tool0_tcp[:3, :3] = R_TOOL0_TCP
    T_tool0_tcp[2, 3] = tcp_offset
    return F @ T_tool0_tcp
