"""Typed interfaces of the cell's devices: arm, parallel gripper, depth camera and clock.

A backend (simulation or real drivers) implements these; the supervisor and its behaviours only
see these types. Specs and results are small dataclasses in ``robots.types``; errors are in
``robots.errors``.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable
from dataclasses import dataclass, field

from robots.errors import HardwareError
from robots.trajectory_check import check_trajectory
from robots.types import (
    ArmSpecs,
    CameraFrame,
    CameraSpecs,
    ContactGuard,
    ExecutionResult,
    FloatArray,
    GripperResult,
    GripperSpecs,
    JointTrajectory,
    SafetyState,
)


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

    def execute_guarded(self, trajectory: JointTrajectory, guard: ContactGuard) -> ExecutionResult:
        """Track a trajectory, stopping at the first contact the guard trips on (``guard.trips``:
        the force against ``guard.direction`` above ``guard.force``, any force above
        ``guard.max_force``; a backend that knows only a magnitude passes no vector, and then any
        force above ``guard.force`` stops it): then the result is ``completed=False`` with
        ``contact`` set, and the arm holds where it stopped. Only arms whose specs say
        ``feels_contact``."""
        raise HardwareError(f"{type(self).__name__} cannot feel contact (specs.feels_contact is False)")

    def unlock_protective_stop(self) -> None:
        """Release a protective stop (what the operator's 'unlock' does), at least
        ``specs.unlock_wait_s`` after it. Raises HardwareError when the arm cannot, or is in an
        emergency stop (which only a person may release)."""
        raise HardwareError(f"{type(self).__name__} cannot unlock a protective stop (specs.unlock_wait_s is None)")

    @abc.abstractmethod
    def stop(self) -> None:
        """Decelerate to standstill and hold."""

    @abc.abstractmethod
    def safety_state(self) -> SafetyState: ...

    def speed_fraction(self) -> float:
        """The fraction of its commanded speed the arm runs at now (a UR's speed slider times its
        speed scaling); 1.0 for an arm without one."""
        return 1.0

    def validate(self, trajectory: JointTrajectory, *, tolerance: float = 1e-3) -> None:
        """Refuse a trajectory that does not fit this arm (shared by every backend)."""
        check_trajectory(trajectory, self.specs, current=self.joint_positions(), tolerance=tolerance)

    def check_motion(self, trajectory: JointTrajectory) -> None:
        """Refuse (InvalidTrajectoryError) a planned trajectory this arm would refuse when sent from
        its own start: its limits, and whatever more its driver checks (a UR's workspace box). No
        command, no reading: the planner asks before a plan is taken, so that a motion the arm would
        refuse mid-attempt is a candidate passed over, not a fault."""
        check_trajectory(trajectory, self.specs)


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
    def capture(self) -> CameraFrame:
        """A frame of the scene as it is now: exposed after this call began (never one buffered from
        before it, e.g. from before the last motion ended), ``timestamp`` its exposure on the cell's
        ``Clock`` (the clock ``CellHardware.clock`` reads). PERCEIVE refuses a frame stamped before
        it began or after the clock's now (``frame_stamp_problem``)."""


# A stamp may sit this much before the call that asked for it: the RealSense maps the host's wall
# clock onto the monotonic one, and the two can slew apart by microseconds between two readings.
# Far below a frame period (33 ms at 30 fps) or any motion, so no frame of an earlier scene passes.
FRAME_STAMP_SLACK_S = 1e-3


def frame_stamp_problem(timestamp: float, since: float, now: float) -> str:
    """Why a frame stamped ``timestamp`` does not show the scene between ``since`` (when the arm was
    last known at rest) and ``now``, all on the cell's clock; "" when it does."""
    if not math.isfinite(timestamp):
        return f"stamped {timestamp} (not a time on the clock)"
    if timestamp < since - FRAME_STAMP_SLACK_S:
        return f"stamped {timestamp:.6f} s, {since - timestamp:.3f} s before {since:.6f} s (an older scene)"
    if timestamp > now + FRAME_STAMP_SLACK_S:
        return f"stamped {timestamp:.6f} s, {timestamp - now:.3f} s after the clock's now {now:.6f} s"
    return ""


@dataclass
class CellHardware:
    """The devices of one cell, as a backend hands them to the supervisor."""

    arm: Arm
    gripper: Gripper
    camera: DepthCamera
    clock: Clock
    extra_cameras: dict[str, DepthCamera] = field(default_factory=dict)
    backend_name: str = ""
    closer: Callable[[], None] | None = None  # releases the devices (disconnect, close the simulator)

    def close(self) -> None:
        if self.closer is not None:
            self.closer()
