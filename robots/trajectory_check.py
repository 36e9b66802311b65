"""Pre-motion validation of joint trajectories against an arm's specs (every backend uses it)."""

from __future__ import annotations

import numpy as np

from robots.errors import InvalidTrajectoryError
from robots.types import ArmSpecs, FloatArray, JointTrajectory


def check_trajectory(
    traj: JointTrajectory,
    specs: ArmSpecs,
    *,
    current: FloatArray | None = None,
    tolerance: float = 1e-3,
    start_tolerance: float = 0.02,
) -> None:
    """Raise InvalidTrajectoryError naming the first violated limit (joint, sample, value)."""
    n = specs.dof
    q, qd = np.asarray(traj.positions), np.asarray(traj.velocities)
    t = np.asarray(traj.times)
    if q.ndim != 2 or q.shape[1] != n:
        raise InvalidTrajectoryError(f"positions have shape {q.shape}, expected (T, {n})")
    if qd.shape != q.shape or t.shape != (q.shape[0],):
        raise InvalidTrajectoryError(f"times {t.shape} / velocities {qd.shape} do not match positions {q.shape}")
    if len(t) < 2:
        raise InvalidTrajectoryError("a trajectory needs at least 2 samples")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(t))):
        raise InvalidTrajectoryError("trajectory contains NaN or inf")
    if abs(t[0]) > 1e-9 or np.any(np.diff(t) <= 0):
        raise InvalidTrajectoryError("times must start at 0 and strictly increase")
    names = specs.joint_names

    def _fail(kind: str, arr: FloatArray, bound: FloatArray, unit: str) -> None:
        k, j = np.argwhere(arr)[0]
        raise InvalidTrajectoryError(
            f"{kind} limit violated at sample {k} (t={t[k]:.3f}s) on joint {names[j]}: bound {bound[j]:.4f} {unit}"
        )

    lo, hi = specs.lower_limits, specs.upper_limits
    bad = (q < lo - tolerance) | (q > hi + tolerance)
    if bad.any():
        _fail("position", bad, np.where(q < lo - tolerance, lo, hi)[np.argwhere(bad)[0][0]], "rad")
    vbad = np.abs(qd) > specs.velocity_limits * (1 + tolerance) + tolerance
    if vbad.any():
        _fail("velocity", vbad, specs.velocity_limits, "rad/s")
    if traj.accelerations is not None:
        qdd = np.asarray(traj.accelerations)
        abad = np.abs(qdd) > specs.acceleration_limits * (1 + tolerance) + tolerance
        if abad.any():
            _fail("acceleration", abad, specs.acceleration_limits, "rad/s^2")
    if current is not None:
        gap = np.abs(q[0] - current)
        if gap.max() > start_tolerance:
            j = int(np.argmax(gap))
            raise InvalidTrajectoryError(
                f"trajectory starts {gap[j]:.4f} rad away from the current position on joint {names[j]}"
            )
