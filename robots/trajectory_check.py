"""Pre-motion validation of joint trajectories against an arm's specs (every backend uses it).

Every comparison is written so that a non-finite value fails it: a bound is checked as
``not (value <= bound)``, never ``value > bound`` (false against NaN), and limits, tolerances and
the measured start position must be finite before anything else is looked at."""

from __future__ import annotations

import numpy as np

from robots.errors import InvalidTrajectoryError
from robots.types import ArmSpecs, ContactGuard, FloatArray, JointTrajectory


def check_trajectory(
    traj: JointTrajectory,
    specs: ArmSpecs,
    *,
    current: FloatArray | None = None,
    tolerance: float = 1e-3,
    start_tolerance: float = 0.02,
) -> None:
    """Raise InvalidTrajectoryError naming the first violated limit (joint, sample, value)."""
    require_finite_specs(specs)
    for name, v in (("tolerance", tolerance), ("start_tolerance", start_tolerance)):
        if not (np.isfinite(v) and v >= 0):
            raise InvalidTrajectoryError(f"{name} = {v} is not finite and >= 0: refusing to check against it")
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
    bad = ~((q >= lo - tolerance) & (q <= hi + tolerance))
    if bad.any():
        _fail("position", bad, np.where(q < lo - tolerance, lo, hi)[np.argwhere(bad)[0][0]], "rad")
    vbad = ~(np.abs(qd) <= specs.velocity_limits * (1 + tolerance) + tolerance)
    if vbad.any():
        _fail("velocity", vbad, specs.velocity_limits, "rad/s")
    if traj.accelerations is not None:
        qdd = np.asarray(traj.accelerations)
        if qdd.shape != q.shape or not np.all(np.isfinite(qdd)):
            raise InvalidTrajectoryError(f"accelerations {qdd.shape} are not finite values shaped like the positions")
        abad = ~(np.abs(qdd) <= specs.acceleration_limits * (1 + tolerance) + tolerance)
        if abad.any():
            _fail("acceleration", abad, specs.acceleration_limits, "rad/s^2")
    if current is not None:
        check_start(q[0], current, start_tolerance, names)


def check_start(q0: FloatArray, current: FloatArray, tolerance: float, names: tuple[str, ...]) -> None:
    """The first sample must be within ``tolerance`` rad of the measured joints (all finite)."""
    cur = np.asarray(current, dtype=float)
    if cur.shape != q0.shape or not np.all(np.isfinite(cur)):
        raise InvalidTrajectoryError(f"the current joint positions {cur.tolist()} are not finite: no motion")
    gap = np.abs(q0 - cur)
    if not (gap.max() <= tolerance):
        j = int(np.argmax(gap))
        raise InvalidTrajectoryError(
            f"trajectory starts {gap[j]:.4f} rad away from the current position on joint {names[j]}"
        )


def require_finite_specs(specs: ArmSpecs) -> None:
    """Refuse specs whose limits could not bound anything: a non-finite or non-positive limit (a
    NaN makes every comparison false), or lower limits not below the upper ones."""
    for name in ("lower_limits", "upper_limits", "velocity_limits", "acceleration_limits"):
        arr = np.asarray(getattr(specs, name), dtype=float)
        if arr.shape != (specs.dof,) or not np.all(np.isfinite(arr)):
            raise InvalidTrajectoryError(f"arm specs: {name} {arr.tolist()} is not finite: refusing to move")
    if not np.all(np.asarray(specs.velocity_limits) > 0) or not np.all(np.asarray(specs.acceleration_limits) > 0):
        raise InvalidTrajectoryError("arm specs: velocity and acceleration limits must be > 0")
    if not np.all(np.asarray(specs.lower_limits) < np.asarray(specs.upper_limits)):
        raise InvalidTrajectoryError("arm specs: lower_limits must be below upper_limits")
    if not (np.isfinite(specs.max_tracking_error) and specs.max_tracking_error > 0):
        raise InvalidTrajectoryError(
            f"arm specs: max_tracking_error = {specs.max_tracking_error} is not finite and > 0: refusing to move"
        )


def check_guard(guard: ContactGuard) -> None:
    """Refuse a guard that could not stop anything: a force that is not finite and > 0, a direction
    that is not three finite numbers of non-zero length (a UR's contact detection given NaN is off
    without a word), a ``max_force`` that is not finite and > 0."""
    if not (np.isfinite(guard.force) and guard.force > 0):
        raise InvalidTrajectoryError(f"guard force {guard.force} N is not finite and > 0")
    if guard.max_force is not None and not (np.isfinite(guard.max_force) and guard.max_force > 0):
        raise InvalidTrajectoryError(f"guard max_force {guard.max_force} N is not finite and > 0")
    if guard.direction is not None:
        d = np.asarray(guard.direction, dtype=float)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or not (np.linalg.norm(d) > 1e-9):
            raise InvalidTrajectoryError(f"guard direction {list(guard.direction)} is not a finite, non-zero 3-vector")
