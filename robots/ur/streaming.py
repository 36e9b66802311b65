"""Resampling a JointTrajectory at the arm's servo rate, and the checks run on what will be sent.

The stream is what the robot receives, so the limits are checked on it (not only on the planner's
samples): positions, the velocity implied by consecutive targets, the acceleration implied by three
(the arm at rest before the first target and after the last), and the workspace box for the TCP
and the flange at every target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.errors import InvalidTrajectoryError
from robots.types import FloatArray, JointTrajectory
from robots.ur.kinematics import flange_poses, tcp_poses


@dataclass(frozen=True)
class ServoStream:
    dt: float
    positions: FloatArray  # (K, 6) servoJ targets, one per control period

    def __len__(self) -> int:
        return int(self.positions.shape[0])


def resample(traj: JointTrajectory, rate_hz: float) -> ServoStream:
    """Cubic Hermite interpolation (positions + velocities) at ``1 / rate_hz``; the last target is
    the trajectory's last sample, held for one period."""
    dt = 1.0 / rate_hz
    t = np.asarray(traj.times, dtype=float)
    q = np.asarray(traj.positions, dtype=float)
    v = np.asarray(traj.velocities, dtype=float)
    n_steps = int(np.ceil(t[-1] / dt - 1e-9))
    ts = np.minimum(np.arange(n_steps + 1) * dt, t[-1])
    idx = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, len(t) - 2)
    h = (t[idx + 1] - t[idx])[:, None]
    s = ((ts - t[idx])[:, None]) / h
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    out = h00 * q[idx] + h10 * h * v[idx] + h01 * q[idx + 1] + h11 * h * v[idx + 1]
    return ServoStream(dt=dt, positions=out)


def check_stream(
    stream: ServoStream,
    *,
    joint_names: tuple[str, ...],
    lower: FloatArray,
    upper: FloatArray,
    velocity_limits: FloatArray,
    acceleration_limits: FloatArray,
    workspace_min: FloatArray,
    workspace_max: FloatArray,
    model: str,
    tcp_offset: float,
    tolerance: float = 1e-3,
) -> None:
    """Raise InvalidTrajectoryError naming the first target that leaves a limit or the box. Every
    comparison fails on a non-finite value (``not (x <= bound)``), and the bounds must be finite."""
    q = stream.positions
    for name, arr in (
        ("joint lower limits", lower),
        ("joint upper limits", upper),
        ("velocity limits", velocity_limits),
        ("acceleration limits", acceleration_limits),
        ("workspace_min", workspace_min),
        ("workspace_max", workspace_max),
    ):
        if not np.all(np.isfinite(np.asarray(arr, dtype=float))):
            raise InvalidTrajectoryError(f"{name} {np.asarray(arr).tolist()} are not finite: refusing to stream")
    if not np.all(np.isfinite(q)):
        raise InvalidTrajectoryError("servo targets contain NaN or inf")
    bad = ~((q >= lower - tolerance) & (q <= upper + tolerance))
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise InvalidTrajectoryError(
            f"servo target {k} (t={k * stream.dt:.3f}s): joint {joint_names[j]} = {q[k, j]:.4f} rad "
            f"outside [{lower[j]:.4f}, {upper[j]:.4f}]"
        )
    vel = np.abs(np.diff(q, axis=0)) / stream.dt  # none for a single target
    vbad = ~(vel <= velocity_limits * (1 + tolerance) + tolerance)
    if vbad.any():
        k, j = np.argwhere(vbad)[0]
        raise InvalidTrajectoryError(
            f"servo targets {k}->{k + 1} (t={k * stream.dt:.3f}s): joint {joint_names[j]} would move at "
            f"{vel[k, j]:.3f} rad/s, limit {velocity_limits[j]:.3f} rad/s"
        )
    _check_acceleration(q, stream.dt, joint_names, np.asarray(acceleration_limits, dtype=float))
    lo, hi = np.asarray(workspace_min, dtype=float), np.asarray(workspace_max, dtype=float)
    for what, poses in (
        ("TCP", tcp_poses(q, model, tcp_offset)),
        ("flange", flange_poses(q, model)),
    ):
        p = poses[:, :3, 3]
        out = np.any(~((p >= lo - tolerance) & (p <= hi + tolerance)), axis=1)
        if out.any():
            k = int(np.argmax(out))
            raise InvalidTrajectoryError(
                f"servo target {k} (t={k * stream.dt:.3f}s): {what} at "
                f"({p[k, 0]:.3f}, {p[k, 1]:.3f}, {p[k, 2]:.3f}) m leaves the workspace box "
                f"[{lo[0]:.3f}, {hi[0]:.3f}] x [{lo[1]:.3f}, {hi[1]:.3f}] x [{lo[2]:.3f}, {hi[2]:.3f}] m "
                "(robot base frame)"
            )


# Resampling a planned motion at another rate overshoots its acceleration a little (cubic Hermite
# between samples): measured at most 1.09x the limit (planned at 125 Hz, streamed at 500 Hz; 0.99x
# at the same rate). What this catches is orders of magnitude above: a jump to speed in one period
ACCELERATION_MARGIN = 1.25


def _check_acceleration(q: FloatArray, dt: float, names: tuple[str, ...], limits: FloatArray) -> None:
    """The acceleration the targets ask for, the arm at rest at the first target before the stream
    and at the last after it: a stream that starts or ends at speed is refused (at its end servoStop
    would coast the arm past the last checked target)."""
    padded = np.vstack([q[:1], q, q[-1:]])
    acc = np.abs(np.diff(padded, n=2, axis=0)) / dt**2
    bad = ~(acc <= limits * ACCELERATION_MARGIN)
    if bad.any():
        k, j = np.argwhere(bad)[0]  # acc[k] is at target k
        raise InvalidTrajectoryError(
            f"servo target {k} of {len(q)} (t={k * dt:.3f}s): joint {names[j]} would accelerate at "
            f"{acc[k, j]:.2f} rad/s^2, limit {limits[j]:.2f} rad/s^2 (a stream starts and ends at rest)"
        )
