"""Typed interfaces of the cell's devices: arm, parallel gripper, depth camera and clock.

A backend (simulation or real drivers) implements these; the supervisor and its behaviours only
see these types. Specs are small frozen dataclasses; errors are in ``robots.errors``.
"""

from __future__ import annotations

import abc
import enum
from dataclasses import dataclass, field

import numpy as np

from cell.types import CameraFrame, CameraIntrinsics, ExecutionResult, FloatArray, GripperResult, JointTrajectory


class SafetyState(enum.Enum):
    NORMAL = "normal"
    PROTECTIVE_STOP = "protective_stop"
    EMERGENCY_STOP = "emergency_stop"


@dataclass(frozen=True)
class ArmSpecs:
    joint_names: tuple[str, ...]
    lower_limits: FloatArray
    upper_limits: FloatArray
    velocity_limits: FloatArray  # rad/s
    acceleration_limits: FloatArray  # rad/s^2 (chosen by the project: URDFs carry none)
    control_rate_hz: float
    max_tracking_error: float = 0.05  # rad; beyond this execution stops with TrackingError

    @property
    def dof(self) -> int:
        return len(self.joint_names)


@dataclass(frozen=True)
class GripperSpecs:
    min_width: float  # m, fully closed
    max_width: float  # m, fully open (stroke)
    max_force: float  # N
    max_speed: float  # m/s
    finger_width: float = 0.022  # pad size along the approach axis... see cell.grasping.hand for the full hand


@dataclass(frozen=True)
class CameraSpecs:
    name: str
    intrinsics: CameraIntrinsics
    min_depth: float
    max_depth: float
    depth_noise_std: float = 0.0  # m at 1 m (0 when noise is off)
    extra: dict[str, float] = field(default_factory=dict)


class Clock(abc.ABC):
    """Time source the supervisor uses for timeouts: sim time in simulation, wall time on hardware."""

    @abc.abstractmethod
    def now(self) -> float: ...

    @abc.abstractmethod
    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` of this clock pass (the sim steps physics)."""


class Arm(abc.ABC):
    specs: ArmSpecs

    @abc.abstractmethod
    def joint_positions(self) -> FloatArray: ...

    @abc.abstractmethod
    def joint_velocities(self) -> FloatArray: ...

    @abc.abstractmethod
    def tcp_pose(self) -> FloatArray:
        """4x4 pose of the tool centre point in the world (base) frame."""

    @abc.abstractmethod
    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        """Track a time-parameterised trajectory. Raises InvalidTrajectoryError before motion when
        it violates the specs, SafetyStopError / TrackingError during motion."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Decelerate to standstill and hold."""

    @abc.abstractmethod
    def safety_state(self) -> SafetyState: ...

    def validate(self, trajectory: JointTrajectory, *, tolerance: float = 1e-3) -> None:
        """Refuse a trajectory that does not fit this arm (shared by every backend)."""
        from robots.trajectory_check import check_trajectory

        check_trajectory(trajectory, self.specs, current=self.joint_positions(), tolerance=tolerance)


class Gripper(abc.ABC):
    specs: GripperSpecs

    @abc.abstractmethod
    def open(self, width: float | None = None, speed: float | None = None) -> GripperResult: ...

    @abc.abstractmethod
    def close(self, speed: float | None = None, force: float | None = None) -> GripperResult: ...

    @abc.abstractmethod
    def width(self) -> float: ...


class DepthCamera(abc.ABC):
    specs: CameraSpecs

    @abc.abstractmethod
    def capture(self) -> CameraFrame: ...


@dataclass
class CellHardware:
    """The devices of one cell, as a backend hands them to the supervisor."""

    arm: Arm
    gripper: Gripper
    camera: DepthCamera
    clock: Clock
    extra_cameras: dict[str, DepthCamera] = field(default_factory=dict)
    backend_name: str = ""

    def close(self) -> None:
        closer = getattr(self, "_closer", None)
        if closer is not None:
            closer()


def as_float_array(values: object) -> FloatArray:
    return np.asarray(values, dtype=float)
