"""A stand-in for ur-rtde's ``RTDEControlInterface`` / ``RTDEReceiveInterface`` (same method names,
arguments and return types) over one simulated controller, recording every command with a
timestamp and the calling thread.

The controller model is what the driver relies on: joints follow servoJ targets one period late,
``initPeriod``/``waitPeriod`` pace the loop on wall time like ur-rtde's, a protective stop can be
triggered at the Nth servoJ, a servoJ call can stall, the controller-side watchdog (setWatchdog)
stops the control script when kicks stop, and the link can drop.
"""

from __future__ import annotations

import datetime
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Command:
    t: float
    name: str
    args: tuple[Any, ...]
    thread: str


@dataclass
class FakeController:
    q: np.ndarray = field(default_factory=lambda: np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0]))
    safety_mode: int = 1
    robot_mode: int = 7
    program_running: bool = True
    connected: bool = True
    reachable: bool = True
    protective_stop_at: int | None = None  # index of the servoJ call that trips a protective stop
    emergency_stop_at: int | None = None
    stall_at: tuple[int, float] | None = None  # (servoJ index, seconds the call blocks)
    contact_at: int | None = None  # servoJ index from which contact detection (when started) sees contact
    mode_at: tuple[int, int] | None = None  # (servoJ index, safety mode): the mode changes, servoJ still accepted
    refuse_at: int | None = None  # servoJ index from which servoJ returns False, the safety mode unchanged
    robot_mode_at: tuple[int, int] | None = None  # (servoJ index, robot mode): e.g. 3 POWER_OFF, servoJ accepted
    force_nan_at: int | None = None  # servoJ index from which getActualTCPForce reads NaN (a broken sensor)
    data_frozen_at: int | None = None  # servoJ index from which the receive data stops updating (stale)
    clock_back_at: int | None = None  # servoJ index at which the controller's timestamp restarts from 0
    contact_force: float = 25.0  # N the TCP force reads once in contact
    force_offset: float = 0.0  # N (base z) the TCP force reads with nothing touched (a payload set off)
    contact_detection: list[float] | None = None  # the direction given to startContactDetection
    unlock_after_s: float = 5.0  # the controller refuses an unlock until this long after the stop
    unlock_lag_s: float = 0.0  # s after an accepted unlock before the safety mode reads NORMAL (as a UR's)
    stopped_at: float | None = None
    lag_periods: int = 1
    target_speed_fraction: float = 1.0  # the pendant's speed slider
    speed_scaling: float = 1.0  # the controller's runtime speed scaling
    commands: list[Command] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    watchdog_min_hz: float | None = None
    last_kick: float | None = None
    servo_count: int = 0
    kicks: int = 0
    servoing: bool = False
    _pending: list[np.ndarray] = field(default_factory=list)
    started: float = field(default_factory=time.monotonic)  # the controller's clock starts here
    _frozen: tuple[float, list[float]] | None = None  # (timestamp, joints) the receive side stays at
    lock: threading.Lock = field(default_factory=threading.Lock)

    def record(self, name: str, *args: Any) -> None:
        with self.lock:
            self.commands.append(Command(time.monotonic(), name, args, threading.current_thread().name))

    def named(self, name: str) -> list[Command]:
        with self.lock:
            return [c for c in self.commands if c.name == name]

    def motion_commands(self) -> list[Command]:
        """Everything that could move the arm."""
        return [c for c in self.commands if c.name in ("servoJ", "moveJ", "speedJ")]

    def check_watchdog(self, now: float) -> None:
        if (
            self.watchdog_min_hz
            and self.last_kick is not None
            and self.program_running
            and now - self.last_kick > 1.0 / self.watchdog_min_hz
        ):
            self.program_running = False
            self.servoing = False
            self.events.append((self.last_kick + 1.0 / self.watchdog_min_hz, "controller watchdog stop"))

    def protective_stop(self) -> None:
        self.safety_mode, self.program_running, self.servoing = 3, False, False
        self.stopped_at = time.monotonic()
        self.events.append((time.monotonic(), "protective stop"))

    def freeze(self) -> None:
        """The receive side stops updating now: it keeps the last package's stamp and joints."""
        self._frozen = (self.timestamp(), self.q.tolist())

    def timestamp(self) -> float:
        """The controller's clock (s since it started), as RTDE stamps its packages."""
        return time.monotonic() - self.started

    def in_contact(self) -> bool:
        return self.contact_at is not None and self.servo_count > self.contact_at


class FakeRTDEControl:
    def __init__(self, robot: FakeController, hostname: str, frequency: float = -1.0) -> None:
        self.robot, self.hostname, self.frequency = robot, hostname, frequency
        self._dt = 1.0 / frequency if frequency > 0 else 0.002

    def _live(self) -> None:
        if not self.robot.connected:
            raise RuntimeError("RTDE control interface is not connected")
        self.robot.check_watchdog(time.monotonic())

    def servoJ(
        self, q: list[float], speed: float, acceleration: float, t: float, lookahead: float, gain: float
    ) -> bool:
        r = self.robot
        self._live()
        r.record("servoJ", list(q), speed, acceleration, t, lookahead, gain)
        idx = r.servo_count
        r.servo_count += 1
        if r.stall_at is not None and r.stall_at[0] == idx:
            time.sleep(r.stall_at[1])
            r.record("servoJ returned from the stall")
            r.check_watchdog(time.monotonic())
        if idx == r.protective_stop_at:
            r.protective_stop()
        if idx == r.emergency_stop_at:
            r.safety_mode, r.program_running, r.servoing = 7, False, False
            r.events.append((time.monotonic(), "emergency stop"))
        if r.mode_at is not None and idx == r.mode_at[0]:
            r.safety_mode = r.mode_at[1]  # only the mode: servoJ keeps being accepted
        if r.robot_mode_at is not None and idx == r.robot_mode_at[0]:
            r.robot_mode = r.robot_mode_at[1]
        if idx == r.data_frozen_at:
            r.freeze()
        if idx == r.clock_back_at:
            r.started = time.monotonic()
        if r.refuse_at is not None and idx >= r.refuse_at:
            return False  # only the return value: the mode stays NORMAL
        if not r.program_running:
            return False
        if r.contact_detection is not None and r.in_contact():
            r.servoing = False  # a detected contact stops all movement
            return True
        r.servoing = True
        r._pending.append(np.asarray(q, dtype=float))
        if len(r._pending) > r.lag_periods:
            r.q = r._pending.pop(0)
        return True

    def servoStop(self, a: float = 10.0) -> bool:
        self._live()
        self.robot.record("servoStop", a)
        r = self.robot
        if r._pending:
            r.q = r._pending[-1]
            r._pending.clear()
        r.servoing = False
        return r.program_running

    def stopJ(self, a: float = 2.0, asynchronous: bool = False) -> None:
        self._live()
        self.robot.record("stopJ", a, asynchronous)
        self.robot.servoing = False

    def moveJ(self, q: list[float], speed: float = 1.05, acceleration: float = 1.4, asynchronous: bool = False) -> bool:
        self._live()
        self.robot.record("moveJ", list(q), speed, acceleration, asynchronous)
        if self.robot.program_running:
            self.robot.q = np.asarray(q, dtype=float)
        return self.robot.program_running

    def initPeriod(self) -> datetime.timedelta:
        self.robot.record("initPeriod")
        return datetime.timedelta(seconds=time.monotonic())

    def waitPeriod(self, t_start: datetime.timedelta) -> None:
        end = t_start.total_seconds() + self._dt
        while True:  # like ur-rtde: sleep most of the rest, spin the last half millisecond
            left = end - time.monotonic()
            if left <= 0:
                return
            if left > 0.0005:
                time.sleep(left - 0.0005)

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        self._live()
        self.robot.record("setWatchdog", min_frequency)
        self.robot.watchdog_min_hz = min_frequency
        self.robot.last_kick = time.monotonic()
        return True

    def kickWatchdog(self) -> bool:
        self._live()
        with self.robot.lock:
            self.robot.last_kick = time.monotonic()
            self.robot.kicks += 1
        return True

    def isConnected(self) -> bool:
        return self.robot.connected

    def reconnect(self) -> bool:
        self.robot.record("reconnect")
        if self.robot.reachable:
            self.robot.connected = True
        return self.robot.connected

    def disconnect(self) -> None:
        self.robot.record("disconnect")

    def isProgramRunning(self) -> bool:
        self._live()
        return self.robot.program_running

    def isSteady(self) -> bool:
        return not self.robot.servoing

    def reuploadScript(self) -> bool:
        self.robot.record("reuploadScript")
        r = self.robot
        if r.connected and r.safety_mode in (1, 2) and not r.program_running:
            r.program_running = True
            r.last_kick = None
        return r.program_running

    def stopScript(self) -> None:
        self.robot.record("stopScript")
        self.robot.program_running = False

    def startContactDetection(self, direction: list[float] = [0.0] * 6) -> bool:  # noqa: B006 (ur-rtde's default)
        self._live()
        self.robot.record("startContactDetection", list(direction))
        self.robot.contact_detection = list(direction)
        return True

    def readContactDetection(self) -> bool:
        self._live()
        return self.robot.contact_detection is not None and self.robot.in_contact()

    def stopContactDetection(self) -> bool:
        self._live()
        self.robot.record("stopContactDetection")
        self.robot.contact_detection = None
        return True


class FakeRTDEReceive:
    def __init__(self, robot: FakeController, hostname: str, frequency: float = -1.0) -> None:
        self.robot, self.hostname, self.frequency = robot, hostname, frequency

    def _live(self) -> None:
        if not self.robot.connected:
            raise RuntimeError("RTDE receive interface is not connected")

    def getActualQ(self) -> list[float]:
        self._live()
        return self.robot._frozen[1] if self.robot._frozen else self.robot.q.tolist()

    def getTimestamp(self) -> float:
        self._live()
        return self.robot._frozen[0] if self.robot._frozen else self.robot.timestamp()

    def getActualQd(self) -> list[float]:
        self._live()
        return [0.0] * 6

    def getSafetyMode(self) -> int:
        self._live()
        return self.robot.safety_mode

    def isProtectiveStopped(self) -> bool:
        self._live()
        return self.robot.safety_mode == 3

    def isEmergencyStopped(self) -> bool:
        self._live()
        return self.robot.safety_mode in (6, 7)

    def getRobotMode(self) -> int:
        self._live()
        return self.robot.robot_mode

    def getSpeedScaling(self) -> float:
        self._live()
        return self.robot.speed_scaling

    def getTargetSpeedFraction(self) -> float:
        self._live()
        return self.robot.target_speed_fraction

    def getActualTCPForce(self) -> list[float]:
        self._live()
        r = self.robot
        if r.force_nan_at is not None and r.servo_count > r.force_nan_at:
            return [0.0, 0.0, float("nan"), 0.0, 0.0, 0.0]
        f = (r.contact_force if r.in_contact() else 0.0) + r.force_offset
        return [0.0, 0.0, f, 0.0, 0.0, 0.0]

    def isConnected(self) -> bool:
        return self.robot.connected

    def reconnect(self) -> bool:
        self.robot.record("reconnect", "receive")
        if self.robot.reachable:
            self.robot.connected = True
        return self.robot.connected

    def disconnect(self) -> None:
        pass


def fake_rtde_factory(robot: FakeController):  # type: ignore[no-untyped-def]
    """A ``robots.ur.rtde_loader.RTDEFactory`` opening fakes onto ``robot``."""
    from robots.errors import NotConnectedError

    def factory(host: str, frequency: float) -> tuple[FakeRTDEControl, FakeRTDEReceive]:
        if not robot.reachable:
            raise NotConnectedError(f"cannot connect to the UR controller at {host}: connection refused")
        robot.connected = True
        return FakeRTDEControl(robot, host, frequency), FakeRTDEReceive(robot, host, frequency)

    return factory


class FakeDashboard:
    """ur-rtde's ``DashboardClient`` (port 29999) over the same controller: what the driver uses
    to release a protective stop. Like a UR, it refuses an unlock sooner than 5 s after the stop."""

    def __init__(self, robot: FakeController, hostname: str) -> None:
        self.robot, self.hostname = robot, hostname
        self.connected = False

    def connect(self, timeout_ms: int = 2000) -> None:
        if not self.robot.reachable:
            raise RuntimeError("Failed to connect to dashboard server")
        self.connected = True

    def isConnected(self) -> bool:
        return self.connected

    def disconnect(self) -> None:
        self.connected = False

    def unlockProtectiveStop(self) -> None:
        r = self.robot
        r.record("unlockProtectiveStop")
        if not self.connected:
            raise RuntimeError("dashboard not connected")
        if r.safety_mode != 3:
            return
        if r.stopped_at is not None and time.monotonic() - r.stopped_at < r.unlock_after_s:
            raise RuntimeError("Cannot unlock protective stop until 5s after occurrence")
        if r.unlock_lag_s > 0:  # the reply first, the safety mode with later packages
            threading.Timer(r.unlock_lag_s, setattr, (r, "safety_mode", 1)).start()
        else:
            r.safety_mode = 1

    def closeSafetyPopup(self) -> None:
        self.robot.record("closeSafetyPopup")

    def safetystatus(self) -> str:
        return {1: "Safetystatus: NORMAL", 3: "Safetystatus: PROTECTIVE_STOP"}.get(self.robot.safety_mode, "?")


def fake_dashboard_factory(robot: FakeController):  # type: ignore[no-untyped-def]
    """A ``robots.ur.rtde_loader.DashboardFactory`` opening a ``FakeDashboard`` onto ``robot``."""
    return lambda host: FakeDashboard(robot, host)
