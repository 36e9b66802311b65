"""Time parameterisation with TOPP-RA (ParametrizeConstAccel), sampled at the control rate.

Joint-space paths are piecewise linear and every vertex is a stop: each segment is timed on its
own (a spline through sparse vertices would leave the collision-checked lines at the corners).
Dense paths (Cartesian lines by IK, 5 mm apart) are timed as one cubic spline, whose deviation
from the checked points is negligible. The stretched, sampled output is checked against the arm's
limits with ``robots.trajectory_check.check_trajectory`` and refused when it violates them.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from robots.errors import InvalidTrajectoryError
from robots.trajectory_check import check_trajectory
from robots.types import ArmSpecs, FloatArray, JointTrajectory

logging.getLogger("toppra").setLevel(logging.WARNING)


class TimingError(RuntimeError):
    """TOPP-RA found no parameterisation, or its output violates the limits."""


@dataclass(frozen=True)
class Limits:
    velocity: FloatArray  # rad/s, per joint
    acceleration: FloatArray  # rad/s^2, per joint
    rate_hz: float = 240.0
    safety: float = 0.98  # plan under the limits; TOPP-RA's output is known to overshoot slightly

    @classmethod
    def of(cls, specs: object, scale: float, rate_hz: float) -> Limits:
        """An arm's velocity and acceleration limits (``ArmSpecs``), times ``scale``."""
        v = np.asarray(specs.velocity_limits, float) * scale  # type: ignore[attr-defined]
        a = np.asarray(specs.acceleration_limits, float) * scale  # type: ignore[attr-defined]
        return cls(v, a, rate_hz)


_CONSTRAINTS: dict[bytes, tuple] = {}


def _constraints(lim: Limits) -> tuple:
    """TOPP-RA's joint constraints (path independent; built once per limit set, since their
    constructors format the limit arrays into strings every time)."""
    import toppra.constraint as constraint

    v = lim.velocity * lim.safety
    a = lim.acceleration * lim.safety
    key = v.tobytes() + a.tobytes()
    if key not in _CONSTRAINTS:
        if len(_CONSTRAINTS) > 64:
            _CONSTRAINTS.clear()
        _CONSTRAINTS[key] = (
            constraint.JointVelocityConstraint(np.stack([-v, v], axis=1)),
            constraint.JointAccelerationConstraint(np.stack([-a, a], axis=1)),
        )
    return _CONSTRAINTS[key]


@dataclass(frozen=True)
class _ConstAccel:
    """TOPP-RA's output as ParametrizeConstAccel defines it, evaluated for all sample times at
    once: constant path acceleration between grid points (toppra's own evaluator loops over the
    samples in Python, once per derivative)."""

    path: object  # toppra.SplineInterpolator, s in [0, 1]
    ss: FloatArray  # grid points
    vs: FloatArray  # path velocity at each
    ts: FloatArray  # time at each
    us: FloatArray  # path acceleration after each

    @classmethod
    def of(cls, path: object, ss: FloatArray, vs: FloatArray) -> _ConstAccel:
        ss, vs = np.asarray(ss, float), np.asarray(vs, float)
        ds = np.diff(ss)
        us = 0.5 * (vs[1:] ** 2 - vs[:-1] ** 2) / ds
        ts = np.concatenate([[0.0], np.cumsum(2 * ds / (vs[:-1] + vs[1:]))])
        return cls(path, ss, vs, ts, us)

    @property
    def duration(self) -> float:
        return float(self.ts[-1])

    def sample(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Joint positions, velocities and accelerations at times ``t``."""
        i = np.minimum(np.searchsorted(self.ts, t, side="right") - 1, len(self.us) - 1)
        dt = t - self.ts[i]
        u, v = self.us[i], self.vs[i] + dt * self.us[i]
        s = self.ss[i] + dt * self.vs[i] + 0.5 * dt**2 * self.us[i]
        d1 = self.path(s, 1)  # type: ignore[operator]
        return self.path(s), d1 * v[:, None], self.path(s, 2) * (v**2)[:, None] + d1 * u[:, None]  # type: ignore[operator]


def _toppra_segment(waypoints: FloatArray, lim: Limits, gridpoints: int) -> _ConstAccel:
    import toppra as ta
    import toppra.algorithm as algo

    d = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    ss = np.concatenate([[0.0], np.cumsum(d)])
    ss /= ss[-1]
    path = ta.SplineInterpolator(ss, waypoints)
    pc_v, pc_a = _constraints(lim)
    # a straight segment has the same constraints all along: a coarse grid gives the same profile
    n_grid = 8 if len(waypoints) == 2 else max(gridpoints, 2 * len(waypoints) + 1)
    grid = np.linspace(0.0, 1.0, n_grid)
    inst = algo.TOPPRA([pc_v, pc_a], path, gridpoints=grid)
    sd = inst.compute_parameterization(0.0, 0.0)[1]
    if sd is None or not np.all(np.isfinite(sd)):
        raise TimingError("TOPP-RA found no feasible parameterisation")
    return _ConstAccel.of(path, inst.problem_data.gridpoints, sd)


def _sample(traj: _ConstAccel, dt: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Sample at a fixed step, stretching time so the duration is a whole number of steps
    (slower by at most one step: velocities and accelerations only shrink)."""
    T = traj.duration
    n = max(int(np.ceil(T / dt - 1e-9)), 1)
    k = T / (n * dt)  # <= 1
    t = np.arange(n + 1) * dt
    s = np.minimum(t * k, T)
    q, v, a = traj.sample(s)
    return q, v * k, a * k * k


def _timed_segment(seg: FloatArray, lim: Limits, gridpoints: int, dt: float) -> tuple[FloatArray, ...]:
    """TOPP-RA enforces the limits at its grid points only: densify the grid, then lower the
    limits by the measured overshoot, until the samples are within the limits."""
    cur = lim
    grid = gridpoints
    for _ in range(4):
        q, v, a = _sample(_toppra_segment(seg, cur, grid), dt)
        q[0], q[-1] = seg[0], seg[-1]  # exact ends: the next segment starts where this one stops
        v[0] = v[-1] = 0.0
        over = max(float(np.max(np.abs(v) / lim.velocity)), float(np.max(np.abs(a) / lim.acceleration)))
        if over <= 1.0:
            return q, v, a
        grid *= 3
        cur = Limits(cur.velocity, cur.acceleration, cur.rate_hz, cur.safety / (over * 1.02))
    raise TimingError(f"TOPP-RA output exceeds the limits by {100 * (over - 1):.1f}% after retries")


def time_path(
    waypoints: FloatArray,
    lim: Limits,
    *,
    smooth: bool = False,
    gridpoints: int = 20,
    joint_names: tuple[str, ...] = (),
) -> JointTrajectory:
    """Time a joint path: stop at every vertex (``smooth=False``) or one spline through all."""
    W = np.asarray(waypoints, float)
    # drop repeated points (zero-length segments have no parameterisation)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(W, axis=0), axis=1) > 1e-9])
    W = W[keep]
    dt = 1.0 / lim.rate_hz
    if len(W) < 2:
        q = W[:1].repeat(2, axis=0)
        z = np.zeros_like(q)
        return JointTrajectory(np.array([0.0, dt]), q, z, z.copy(), joint_names)
    pieces = [W] if smooth else [W[i : i + 2] for i in range(len(W) - 1)]
    Q, V, A = [], [], []
    for seg in pieces:
        q, v, a = _timed_segment(seg, lim, gridpoints, dt)
        sl = slice(0 if not Q else 1, None)
        Q.append(q[sl])
        V.append(v[sl])
        A.append(a[sl])
    q, v, a = np.concatenate(Q), np.concatenate(V), np.concatenate(A)
    return JointTrajectory(np.arange(len(q)) * dt, q, v, a, joint_names)


def check_limits(traj: JointTrajectory, limits: object, current: FloatArray | None = None) -> None:
    """Refuse a trajectory that violates the planner's ``ArmLimits`` (the same check the arm runs
    before motion; raises TimingError with its message)."""
    lim = limits
    specs = ArmSpecs(
        joint_names=tuple(lim.joint_names),  # type: ignore[attr-defined]
        lower_limits=np.asarray(lim.lower_limits, float),  # type: ignore[attr-defined]
        upper_limits=np.asarray(lim.upper_limits, float),  # type: ignore[attr-defined]
        velocity_limits=np.asarray(lim.velocity_limits, float),  # type: ignore[attr-defined]
        acceleration_limits=np.asarray(lim.acceleration_limits, float),  # type: ignore[attr-defined]
        control_rate_hz=float(lim.control_rate_hz),  # type: ignore[attr-defined]
    )
    try:
        check_trajectory(traj, specs, current=current)
    except InvalidTrajectoryError as exc:
        raise TimingError(f"limit violation: {exc}") from exc


def concatenate(trajs: list[JointTrajectory]) -> JointTrajectory:
    """Join trajectories that meet at rest (the end of one is the start of the next)."""
    trajs = [t for t in trajs if len(t)]
    if not trajs:
        raise ValueError("nothing to concatenate")
    dt = float(trajs[0].times[1] - trajs[0].times[0])
    Q = [trajs[0].positions] + [t.positions[1:] for t in trajs[1:]]
    V = [trajs[0].velocities] + [t.velocities[1:] for t in trajs[1:]]
    A = [trajs[0].accelerations] + [t.accelerations[1:] for t in trajs[1:]]  # type: ignore[list-item]
    q = np.concatenate(Q)
    return JointTrajectory(np.arange(len(q)) * dt, q, np.concatenate(V), np.concatenate(A), trajs[0].joint_names)
