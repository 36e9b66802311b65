"""ur-rtde's ``RTDEControlInterface`` / ``RTDEReceiveInterface`` (same method names, arguments and
return types) over the virtual cell's simulated UR5.

Every ``servoJ`` is one control period of the controller: the simulated arm is position-controlled
towards the target (moving at the speed the stream implies) for ``1 / frequency`` s of simulated
time, with the controller's checks after every physics step: a robot link pressing on the table,
the bin, the pedestal or (except the fingers) an object harder than ``sim.contact_force_limit``,
or a target outside the joint limits, is a protective stop, as on a UR. The receive side reports
the simulated joint state, the safety and robot modes and the speed scaling (``speed_fraction``:
the pendant's slider). The virtual cell runs in simulated time, so ``waitPeriod`` does not sleep;
the controller-side watchdog (``setWatchdog``) runs on wall time, like the network it guards.

Contact detection (``startContactDetection``) stops all movement once the wrist and the gripper feel
more than ``CONTACT_N`` against the direction it watches (any direction when none is given); the
TCP force reports the net force they feel, in the base frame. A dashboard server
(``VirtualDashboard``) releases a protective stop, refusing to sooner than 5 s (simulated) after it.

``VirtualFaults`` injects what the safety tests need: a protective or emergency stop, a dropped
link or a blocking call at the Nth servoJ.
"""

from __future__ import annotations

import datetime
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from robots import description as D
from robots.errors import NotConnectedError

if TYPE_CHECKING:
    from robots.virtual.shared import SharedWorld

SAFETY_NORMAL, SAFETY_PROTECTIVE, SAFETY_ROBOT_EMERGENCY = 1, 3, 7
ROBOT_MODE_RUNNING = 7
CONTACT_N = 15.0  # N the controller's contact detection responds to
UNLOCK_AFTER_S = 5.0  # a UR refuses to release a protective stop sooner


@dataclass
class VirtualFaults:
    """Failures injected at the Nth servoJ call (0-based, counted over the whole connection)."""

    protective_stop_at: int | None = None
    emergency_stop_at: int | None = None
    disconnect_at: int | None = None
    stall_at: tuple[int, float] | None = None  # (index, wall seconds the call blocks)


@dataclass
class ControllerState:
    safety_mode: int = SAFETY_NORMAL
    robot_mode: int = ROBOT_MODE_RUNNING
    program_running: bool = True
    connected: bool = True
    speed_fraction: float = 1.0  # the pendant's speed slider (getTargetSpeedFraction)
    speed_scaling: float = 1.0  # the controller's runtime scaling (getSpeedScaling)
    watchdog_min_hz: float | None = None
    last_kick: float | None = None  # wall time
    servo_count: int = 0
    events: list[str] = field(default_factory=list)  # why the controller stopped, in order
    contact_detection: bool = False  # startContactDetection is on
    contact_direction: tuple[float, float, float] = (0.0, 0.0, 0.0)  # base frame; zero: any direction
    contact_hit: bool = False  # ... and has seen a contact: all movement stopped
    stopped_at: float | None = None  # simulated time of the last protective stop


class VirtualController:
    def __init__(self, cell: SharedWorld, faults: VirtualFaults | None = None) -> None:
        self.cell = cell
        self.faults = faults or VirtualFaults()
        self.state = ControllerState()
        self._target = cell.world.arm_state()[0]
        self._debt = 0.0  # physics steps owed to the controller's time
        self._lower = np.asarray(D.ARM_LOWER_LIMITS, dtype=float)
        self._upper = np.asarray(D.ARM_UPPER_LIMITS, dtype=float)
        self._lock = threading.Lock()
        self.started = time.monotonic()

    def factory(self, host: str, frequency: float) -> tuple[VirtualRTDEControl, VirtualRTDEReceive]:
        """A ``robots.ur.rtde_loader.RTDEFactory``: both interfaces onto this controller."""
        if not self.state.connected and self.state.events and self.state.events[-1] == "link dropped":
            raise NotConnectedError(f"cannot connect to the UR controller at {host}: the link is down")
        self.state.connected = True
        return VirtualRTDEControl(self, frequency), VirtualRTDEReceive(self)

    # --- the controller's side -------------------------------------------------------------------
    def live(self) -> None:
        if not self.state.connected:
            raise RuntimeError("RTDE interface is not connected")
        self.check_watchdog()

    def check_watchdog(self) -> None:
        s = self.state
        late = s.watchdog_min_hz and s.last_kick is not None and time.monotonic() - s.last_kick > 1 / s.watchdog_min_hz
        if late and s.program_running:
            self.stop_script("controller watchdog: no kick in time")

    def stop_script(self, why: str) -> None:
        self.state.program_running = False
        self.state.events.append(why)
        self.hold()

    def kick(self) -> None:
        with self._lock:
            self.state.last_kick = time.monotonic()

    def hold(self) -> None:
        with self.cell.lock:
            q = self.cell.world.arm_state()[0]
            self._target = q
            self.cell.world.hold_arm(q)

    def inject(self, index: int) -> None:
        f, s = self.faults, self.state
        if f.stall_at is not None and f.stall_at[0] == index:
            time.sleep(f.stall_at[1])  # the call blocks: the client's loop stalls
            self.check_watchdog()
        if index == f.disconnect_at:
            s.connected = False
            s.events.append("link dropped")
            self.hold()  # the controller-side watchdog stops the arm when the link goes
            raise RuntimeError("RTDE control interface: connection lost")
        if index == f.protective_stop_at:
            s.safety_mode, s.stopped_at = SAFETY_PROTECTIVE, self.cell.now()
            self.stop_script("protective stop (injected)")
        if index == f.emergency_stop_at:
            s.safety_mode = SAFETY_ROBOT_EMERGENCY
            self.stop_script("emergency stop (injected)")

    def servo(self, q: list[float], period: float) -> bool:
        """One control period towards ``q``; False when the control script is not running."""
        s = self.state
        index = s.servo_count
        s.servo_count += 1
        self.inject(index)
        if not s.program_running:
            return False
        q_new = np.asarray(q, dtype=float)
        if q_new.shape != (6,) or not np.all(np.isfinite(q_new)):
            self.protective(f"servoJ target {q!r} is not 6 finite joint positions")
            return False
        if np.any(q_new < self._lower) or np.any(q_new > self._upper):
            self.protective(f"servoJ target {np.round(q_new, 4).tolist()} outside the joint limits")
            return False
        if s.contact_hit:  # a detected contact stopped all movement: hold there
            self.cell.world.step(max(1, round(period / self.cell.world.time_step)))
            return True
        self._step_towards(q_new, period)
        return s.program_running

    def protective(self, why: str) -> None:
        self.state.safety_mode = SAFETY_PROTECTIVE
        self.state.stopped_at = self.cell.now()
        self.stop_script(f"protective stop: {why}")

    def dashboard(self, host: str) -> VirtualDashboard:
        """A ``robots.ur.rtde_loader.DashboardFactory`` onto this controller."""
        return VirtualDashboard(self)

    def base_force(self, vec_world: np.ndarray) -> np.ndarray:
        """A world-frame force in the robot's base frame (how the controller reports it)."""
        return self.cell.world.T_world_base[:3, :3].T @ np.asarray(vec_world, float)

    def _detects(self, vec_world: np.ndarray) -> bool:
        """Contact detection: the force against the watched direction (base frame) above CONTACT_N,
        or any force above it when no direction was given (ur-rtde's all-zero default)."""
        f = self.base_force(vec_world)
        d = np.asarray(self.state.contact_direction, float)
        n = float(np.linalg.norm(d))
        return (-float(f @ d) / n if n > 0 else float(np.linalg.norm(f))) > CONTACT_N

    def _step_towards(self, q_new: np.ndarray, period: float) -> None:
        cell = self.cell
        w = cell.world
        with cell.lock:
            q_old = self._target
            qd = (q_new - q_old) / period
            self._debt += period / w.time_step
            n = int(self._debt + 1e-9)
            self._debt -= n
            for k in range(n):
                w.command_arm(q_old + (q_new - q_old) * (k + 1) / n, qd)
                w.step(1)
                if self.state.contact_detection and self._detects(cell.felt_force_vector()):
                    self.state.contact_hit = True
                    self._target = w.arm_state()[0]
                    w.hold_arm(self._target)
                    return
                reason = cell.unexpected_contact()
                if reason is not None:
                    self._target = q_new
                    self.protective(reason)
                    return
            self._target = q_new


class VirtualRTDEControl:
    """The control interface: servoJ streaming, stops, the script and its watchdog."""

    def __init__(self, controller: VirtualController, frequency: float = -1.0) -> None:
        self.controller = controller
        self._dt = 1.0 / frequency if frequency > 0 else 0.002

    def servoJ(
        self, q: list[float], speed: float, acceleration: float, t: float, lookahead: float, gain: float
    ) -> bool:
        self.controller.live()
        return self.controller.servo(q, t if t > 0 else self._dt)

    def servoStop(self, a: float = 10.0) -> bool:
        self.controller.live()
        self.controller.hold()
        return self.controller.state.program_running

    def stopJ(self, a: float = 2.0, asynchronous: bool = False) -> None:
        self.controller.live()
        self.controller.hold()

    def initPeriod(self) -> datetime.timedelta:
        return datetime.timedelta(seconds=time.monotonic())

    def waitPeriod(self, t_start: datetime.timedelta) -> None:
        """Simulated time: servoJ already ran the period, nothing to wait for."""

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        self.controller.live()
        self.controller.state.watchdog_min_hz = min_frequency
        self.controller.kick()
        return True

    def kickWatchdog(self) -> bool:
        self.controller.live()
        self.controller.kick()
        return True

    def isConnected(self) -> bool:
        return self.controller.state.connected

    def reconnect(self) -> bool:
        return self.controller.state.connected

    def disconnect(self) -> None:
        self.controller.hold()

    def isProgramRunning(self) -> bool:
        self.controller.live()
        return self.controller.state.program_running

    def isSteady(self) -> bool:
        return True

    def reuploadScript(self) -> bool:
        s = self.controller.state
        if s.connected and s.safety_mode == SAFETY_NORMAL and not s.program_running:
            s.program_running, s.last_kick = True, None
        return s.program_running

    def stopScript(self) -> None:
        self.controller.stop_script("stopScript")

    def startContactDetection(self, direction: list[float] = [0.0] * 6) -> bool:  # noqa: B006 (ur-rtde's default)
        self.controller.live()
        st = self.controller.state
        st.contact_detection, st.contact_hit = True, False
        st.contact_direction = (float(direction[0]), float(direction[1]), float(direction[2]))
        return True

    def readContactDetection(self) -> bool:
        self.controller.live()
        return self.controller.state.contact_hit

    def stopContactDetection(self) -> bool:
        self.controller.live()
        self.controller.state.contact_detection, self.controller.state.contact_hit = False, False
        return True


class VirtualRTDEReceive:
    """The receive interface: the simulated joint state, modes and speed scaling."""

    def __init__(self, controller: VirtualController) -> None:
        self.controller = controller

    def _live(self) -> None:
        if not self.controller.state.connected:
            raise RuntimeError("RTDE receive interface is not connected")

    def getActualQ(self) -> list[float]:
        self._live()
        with self.controller.cell.lock:
            return self.controller.cell.world.arm_state()[0].tolist()

    def getTimestamp(self) -> float:
        """The controller's clock (s since it started), on wall time like its watchdog: a real
        controller publishes while the arm is idle too."""
        self._live()
        return time.monotonic() - self.controller.started

    def getActualQd(self) -> list[float]:
        self._live()
        with self.controller.cell.lock:
            return self.controller.cell.world.arm_state()[1].tolist()

    def getSafetyMode(self) -> int:
        self._live()
        return self.controller.state.safety_mode

    def isProtectiveStopped(self) -> bool:
        self._live()
        return self.controller.state.safety_mode == SAFETY_PROTECTIVE

    def isEmergencyStopped(self) -> bool:
        self._live()
        return self.controller.state.safety_mode in (6, SAFETY_ROBOT_EMERGENCY)

    def getRobotMode(self) -> int:
        self._live()
        return self.controller.state.robot_mode

    def getSpeedScaling(self) -> float:
        self._live()
        return self.controller.state.speed_scaling

    def getActualTCPForce(self) -> list[float]:
        self._live()
        with self.controller.cell.lock:
            f = self.controller.base_force(self.controller.cell.felt_force_vector())
            return [float(f[0]), float(f[1]), float(f[2]), 0.0, 0.0, 0.0]

    def getTargetSpeedFraction(self) -> float:
        self._live()
        return self.controller.state.speed_fraction

    def isConnected(self) -> bool:
        return self.controller.state.connected

    def reconnect(self) -> bool:
        return self.controller.state.connected

    def disconnect(self) -> None:
        pass


class VirtualDashboard:
    """ur-rtde's ``DashboardClient`` onto the virtual controller: releases protective stops."""

    def __init__(self, controller: VirtualController) -> None:
        self.controller = controller
        self.connected = False

    def connect(self, timeout_ms: int = 2000) -> None:
        if not self.controller.state.connected:
            raise RuntimeError("Failed to connect to dashboard server")
        self.connected = True

    def isConnected(self) -> bool:
        return self.connected

    def disconnect(self) -> None:
        self.connected = False

    def unlockProtectiveStop(self) -> None:
        s = self.controller.state
        if s.safety_mode != SAFETY_PROTECTIVE:
            return
        # 5 s on the clock is 5 s (a sleep of exactly 5 s summed in floats may read 4.999999)
        if s.stopped_at is not None and self.controller.cell.now() - s.stopped_at < UNLOCK_AFTER_S - 1e-9:
            raise RuntimeError("Cannot unlock protective stop until 5s after occurrence")
        s.safety_mode = SAFETY_NORMAL
        s.events.append("protective stop unlocked")

    def closeSafetyPopup(self) -> None:
        pass
