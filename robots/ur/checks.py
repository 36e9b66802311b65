"""Everything the UR driver checks before motion, usable without a robot (the shadow backend runs
the same checks on trajectories that the simulator then executes)."""

from __future__ import annotations

import numpy as np

from robots.description import ARM_JOINTS as JOINT_NAMES
from robots.errors import InvalidTrajectoryError
from robots.settings.devices import RobotConfig
from robots.settings.hardware import URConfig
from robots.trajectory_check import check_trajectory
from robots.types import ArmSpecs, FloatArray, JointTrajectory
from robots.ur.streaming import ServoStream, check_stream, resample


def ur_specs(cfg: URConfig, robot: RobotConfig) -> ArmSpecs:
    """The arm's specs as this project uses it: velocity limits scaled by robot.velocity_scale, and
    velocity and acceleration by hardware.ur.speed_scaling (as if time ran 1/speed_scaling slower)."""
    s = cfg.speed_scaling
    return ArmSpecs(
        joint_names=JOINT_NAMES,
        lower_limits=np.asarray(cfg.lower_limits, dtype=float),
        upper_limits=np.asarray(cfg.upper_limits, dtype=float),
        velocity_limits=np.asarray(cfg.velocity_limits, dtype=float) * robot.velocity_scale * s,
        acceleration_limits=np.asarray(robot.acceleration_limits, dtype=float) * s * s,
        control_rate_hz=cfg.control_rate_hz,
        max_tracking_error=cfg.max_tracking_error,
        feels_contact=True,  # the controller's contact detection (startContactDetection) and TCP force
        unlock_wait_s=cfg.unlock_wait_s,  # the dashboard's unlockProtectiveStop, not sooner than 5 s after
    )


def prepare_stream(trajectory: JointTrajectory, current: FloatArray, cfg: URConfig, specs: ArmSpecs) -> ServoStream:
    """Check the trajectory (specs, start vs ``current``), resample it at the control rate and check
    the servo targets (limits, velocity between targets, TCP and flange in the workspace box).
    Raises InvalidTrajectoryError; returns the targets ``execute`` would send."""
    names = tuple(trajectory.joint_names)
    if names and names != specs.joint_names:
        raise InvalidTrajectoryError(f"trajectory joints {names} do not match the arm's {specs.joint_names}")
    check_trajectory(trajectory, specs, current=current, start_tolerance=cfg.start_tolerance)
    stream = resample(trajectory, cfg.control_rate_hz)
    check_stream(
        stream,
        joint_names=specs.joint_names,
        lower=specs.lower_limits,
        upper=specs.upper_limits,
        velocity_limits=specs.velocity_limits,
        acceleration_limits=specs.acceleration_limits,
        workspace_min=np.asarray(cfg.workspace_min),
        workspace_max=np.asarray(cfg.workspace_max),
        model=cfg.model,
        tcp_offset=cfg.tcp_offset,
    )
    return stream


def check_planned(trajectory: JointTrajectory, cfg: URConfig, specs: ArmSpecs) -> None:
    """``prepare_stream``'s checks on a planned trajectory from its own start (the arm's ``check_motion``:
    nothing read, nothing sent). Raises InvalidTrajectoryError."""
    q = np.asarray(trajectory.positions, dtype=float)
    if q.ndim != 2 or len(q) == 0:
        raise InvalidTrajectoryError(f"a trajectory needs at least 2 samples, got {len(q)}")
    prepare_stream(trajectory, q[0], cfg, specs)
