"""A kinematic dummy cell implementing the cell HAL (robots.hal): the smallest complete backend."""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING

import numpy as np

from robots.hal import Arm, CellHardware, Clock, DepthCamera, Gripper
from robots.types import (
    ArmSpecs,
    CameraFrame,
    CameraIntrinsics,
    CameraSpecs,
    ExecutionResult,
    GripperResult,
    GripperSpecs,
    JointTrajectory,
    SafetyState,
)

if TYPE_CHECKING:
    from robots.settings import CellSettings

__version__ = "0.1.0"
REAL_TIME_FACTOR = 0.05  # a dummy motion of 1 s takes 50 ms of real time


class StepClock(Clock):
    """Simulated time: sleep() advances it (a dummy cell needs no real waiting)."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += max(0.0, seconds)


class DummyArm(Arm):
    def __init__(self, home: np.ndarray, clock: StepClock) -> None:
        n = len(home)
        self.specs = ArmSpecs(
            joint_names=tuple(f"joint_{i + 1}" for i in range(n)),
            lower_limits=np.full(n, -2 * np.pi),
            upper_limits=np.full(n, 2 * np.pi),
            velocity_limits=np.full(n, np.pi),
            acceleration_limits=np.full(n, 10.0),
            control_rate_hz=100.0,
        )
        self.q = np.asarray(home, dtype=float).copy()
        self.clock = clock
        self._stop = threading.Event()

    def joint_positions(self) -> np.ndarray:
        return self.q.copy()

    def joint_velocities(self) -> np.ndarray:
        return np.zeros_like(self.q)

    def tcp_pose(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, 3] = (0.5, 0.0, 0.3)  # a dummy has no kinematics; a fixed pose keeps callers working
        return T

    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        """Follows the samples one control period at a time, so that stop() from another thread
        ends the motion where the arm is (the HAL contract); each second of motion takes REAL_TIME_FACTOR s."""
        self.validate(trajectory)  # the shared pre-motion check every backend should run
        self._stop.clear()
        start, t0 = self.clock.now(), float(trajectory.times[0])
        for t, q in zip(trajectory.times, trajectory.positions, strict=True):
            if self._stop.is_set():
                elapsed = self.clock.now() - start
                return ExecutionResult(False, 0.0, self.q.copy(), elapsed, stop_reason="stop() was called")
            self._wait(start + float(t) - t0 - self.clock.now())
            self.q = np.asarray(q, dtype=float).copy()
        return ExecutionResult(True, 0.0, self.q.copy(), trajectory.duration)

    def _wait(self, seconds: float) -> None:
        if seconds > 0:
            self.clock.sleep(seconds)
            time.sleep(seconds * REAL_TIME_FACTOR)  # a caller's thread gets its turn to stop the motion

    def stop(self) -> None:
        self._stop.set()

    def safety_state(self) -> SafetyState:
        return SafetyState.NORMAL


class DummyGripper(Gripper):
    def __init__(self, object_width: float | None = None) -> None:
        self.specs = GripperSpecs(min_width=0.0, max_width=0.085, max_force=235.0, max_speed=0.15)
        self.object_width = object_width
        self._w = self.specs.max_width

    def open(self, width: float | None = None, speed: float | None = None) -> GripperResult:
        self._w = self.specs.max_width if width is None else float(width)
        return GripperResult(self._w, False)

    def close(self, speed: float | None = None, force: float | None = None) -> GripperResult:
        held = self.object_width is not None and self.object_width < self._w
        self._w = float(self.object_width) if held else self.specs.min_width
        return GripperResult(self._w, held)

    def width(self) -> float:
        return self._w


class TableCamera(DepthCamera):
    """Looks straight down from 0.8 m onto an empty table at z = 0."""

    def __init__(self, clock: Clock, width: int = 64, height: int = 48) -> None:
        self.clock = clock
        K = CameraIntrinsics(width, height, fx=60.0, fy=60.0, cx=width / 2, cy=height / 2)
        self.specs = CameraSpecs(name="main", intrinsics=K, min_depth=0.1, max_depth=2.0)
        self.T = np.eye(4)
        self.T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # optical z down
        self.T[:3, 3] = (0.5, 0.0, 0.8)

    def capture(self) -> CameraFrame:
        K = self.specs.intrinsics
        return CameraFrame(
            rgb=np.full((K.height, K.width, 3), 128, np.uint8),
            depth=np.full((K.height, K.width), 0.8, np.float32),
            intrinsics=K,
            T_world_camera=self.T.copy(),
            timestamp=self.clock.now(),
        )


def make_backend(config: CellSettings) -> CellHardware:
    """Settings of its own come from ``[backend_settings.dummy_cell]`` (checked here: the backend
    owns them): ``object_width`` (m) makes the gripper close on something that wide."""
    from robots.errors import SetupError

    own = config.settings_of("dummy_cell")
    unknown = sorted(set(own) - {"object_width"})
    if unknown:
        raise SetupError(f"backend_settings.dummy_cell: unknown setting(s) {', '.join(unknown)} (known: object_width)")
    width = own.get("object_width")
    number = isinstance(width, (int, float)) and not isinstance(width, bool)
    if width is not None and not (number and 0 < width < 0.085):
        raise SetupError(f"backend_settings.dummy_cell.object_width = {width!r}: a width in m, between 0 and 0.085")
    clock = StepClock()
    return CellHardware(
        arm=DummyArm(np.asarray(config.robot.home, dtype=float), clock),
        gripper=DummyGripper(object_width=None if width is None else float(width)),
        camera=TableCamera(clock),
        clock=clock,
        backend_name="dummy_cell",
    )
