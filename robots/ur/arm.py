"""``robots.hal.Arm`` for a Universal Robots arm over RTDE (ur-rtde), streaming servoJ.

Before anything is sent, a trajectory is checked (``robots.trajectory_check.check_trajectory``
against the specs and the current position), resampled at the control rate, and the resampled
targets are checked again: joint limits, the velocity between consecutive targets, and the TCP and
flange against the workspace box. Only then does the loop stream one servoJ target per period
(``initPeriod`` / ``waitPeriod``), reading the safety state every period and checking that the
data is new (the controller's RTDE timestamp moves on: ``robots.ur.freshness``).
"""

from __future__ import annotations

import contextlib
import gc
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from robots.errors import (
    DeviceTimeoutError,
    HardwareError,
    NotConnectedError,
    SafetyStopError,
    SensorError,
    TrackingError,
    WatchdogStopError,
)
from robots.hal import Arm
from robots.settings.devices import RobotConfig
from robots.settings.hardware import URConfig
from robots.trajectory_check import check_guard
from robots.types import ContactEvent, ContactGuard, ExecutionResult, FloatArray, JointTrajectory, SafetyState
from robots.ur.checks import check_planned, prepare_stream, ur_specs
from robots.ur.freshness import RTDEFreshness
from robots.ur.kinematics import tcp_poses
from robots.ur.rtde_loader import DashboardFactory, RTDEFactory, dashboard_client, rtde_interfaces
from robots.ur.safety import (
    ROBOT_MODE_RUNNING,
    SAFETY_PROTECTIVE_STOP,
    robot_mode_name,
    safety_mode_name,
    safety_state_of,
    stop_kind,
)
from robots.ur.streaming import ServoStream
from robots.ur.watchdog import ServoWatchdog


def world_T_base(robot: RobotConfig) -> FloatArray:
    """Pose of the controller's ``base`` frame in the world. The URDF's ``base_link`` (placed by
    robot.base_position / base_yaw, as in the simulator) is ``base`` turned by pi about z."""
    x, y, z = robot.base_position
    c, s = np.cos(robot.base_yaw + np.pi), np.sin(robot.base_yaw + np.pi)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = (x, y, z + robot.pedestal_height)
    return T


@contextlib.contextmanager
def _no_gc_pauses() -> Iterator[None]:
    """No garbage collection while a trajectory streams: a full collection of a large heap takes
    about 0.1 s, longer than the client watchdog allows, and would stop the arm mid-trajectory. It
    runs after the stream instead. (Not a collection before it either: holding the interpreter that
    long would starve the thread that kicks the controller's watchdog.)"""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


class URArm(Arm):
    def __init__(
        self,
        cfg: URConfig,
        robot: RobotConfig | None = None,
        *,
        rtde_factory: RTDEFactory | None = None,
        dashboard_factory: DashboardFactory | None = None,
        connect: bool = True,
    ) -> None:
        self.cfg = cfg
        self.robot = robot or RobotConfig()
        self._factory = rtde_factory or rtde_interfaces
        self._dashboard_factory = dashboard_factory or dashboard_client
        self.specs = ur_specs(cfg, self.robot)
        self.T_world_base = world_T_base(self.robot)
        self.control: Any = None
        self.receive: Any = None
        self._lock = threading.Lock()  # serialises this process's calls on the control interface
        self._watchdog: ServoWatchdog | None = None
        self._stop_requested = threading.Event()
        self.last_stream: ServoStream | None = None
        self._force_bias = np.zeros(3)  # the TCP force at rest before a guarded motion (base frame, N)
        if connect:
            self.connect()

    # --- connection -----------------------------------------------------------------------------
    def connect(self) -> None:
        if self._watchdog is not None:  # connecting again: one watchdog thread only
            self._watchdog.close()
            self._watchdog = None
        last: Exception | None = None
        for attempt in range(self.cfg.connect_attempts):
            try:
                self.control, self.receive = self._factory(self.cfg.host, self.cfg.control_rate_hz)
                break
            except NotConnectedError as exc:
                last = exc
                if attempt + 1 < self.cfg.connect_attempts:
                    time.sleep(self.cfg.reconnect_wait_s)
        else:
            raise NotConnectedError(f"{last} (after {self.cfg.connect_attempts} attempts)")
        self._call(self.control.setWatchdog, self.cfg.robot_watchdog_min_hz)
        self._watchdog = ServoWatchdog(
            self.control,
            timeout=self.cfg.watchdog_timeout_s,
            robot_min_hz=self.cfg.robot_watchdog_min_hz,
            stop=self._emergency_servo_stop,
            lock=self._lock,
        )

    def reconnect(self) -> None:
        """Re-open dropped RTDE connections (never in the middle of a trajectory)."""
        self._require()
        for attempt in range(self.cfg.connect_attempts):
            try:
                ok_r = self.receive.isConnected() or self.receive.reconnect()
                ok_c = self.control.isConnected() or self.control.reconnect()
            except RuntimeError:  # ur-rtde raises when the controller is still unreachable
                ok_r = ok_c = False
            if ok_r and ok_c:
                self._call(self.control.setWatchdog, self.cfg.robot_watchdog_min_hz)
                return
            if attempt + 1 < self.cfg.connect_attempts:
                time.sleep(self.cfg.reconnect_wait_s)
        raise NotConnectedError(f"UR controller at {self.cfg.host}: reconnect failed {self.cfg.connect_attempts} times")

    def disconnect(self) -> None:
        if self._watchdog is not None:
            self._watchdog.close()
            self._watchdog = None
        for iface in (self.control, self.receive):
            if iface is not None:
                with contextlib.suppress(Exception):  # closing a dead link is not worth an error
                    iface.disconnect()
        self.control = self.receive = None

    def _require(self) -> None:
        if self.control is None or self.receive is None:
            raise NotConnectedError(f"UR arm at {self.cfg.host} is not connected (call connect())")

    def _call(self, fn: Any, *args: Any) -> Any:
        try:
            return fn(*args)
        except RuntimeError as exc:  # ur-rtde raises RuntimeError when the link or script is gone
            raise NotConnectedError(f"UR controller at {self.cfg.host}: {exc}") from None

    # --- state ------------------------------------------------------------------------------------
    def joint_positions(self) -> FloatArray:
        self._require()
        return np.asarray(self._call(self.receive.getActualQ), dtype=float)

    def joint_velocities(self) -> FloatArray:
        self._require()
        return np.asarray(self._call(self.receive.getActualQd), dtype=float)

    def tcp_pose(self) -> FloatArray:
        """TCP in the world from the measured joints and the nominal kinematics (the same model
        the workspace check uses, so what is reported is what was checked)."""
        return self.T_world_base @ tcp_poses(self.joint_positions(), self.cfg.model, self.cfg.tcp_offset)

    def safety_state(self) -> SafetyState:
        self._require()
        r = self.receive
        return safety_state_of(
            int(self._call(r.getSafetyMode)),
            bool(self._call(r.isProtectiveStopped)),
            bool(self._call(r.isEmergencyStopped)),
        )

    def _raise_if_stopped(self, when: str) -> None:
        state = self.safety_state()
        if state is SafetyState.NORMAL:
            return
        r = self.receive
        mode = int(self._call(r.getSafetyMode))
        protective, emergency = bool(self._call(r.isProtectiveStopped)), bool(self._call(r.isEmergencyStopped))
        kind = stop_kind(mode, protective, emergency)
        flags = [name for name, on in (("protective stop flag", protective), ("emergency stop flag", emergency)) if on]
        quiet = safety_state_of(mode, False, False) is SafetyState.NORMAL  # the flags came before the mode
        said = safety_mode_name(mode) + (f" ({', '.join(flags)} set)" if flags and quiet else "")
        raise SafetyStopError(f"UR arm at {self.cfg.host}: {said} {when}", kind=kind)

    # --- motion -----------------------------------------------------------------------------------
    def prepare(self, trajectory: JointTrajectory) -> ServoStream:
        """Every check, no command: the servo targets that ``execute`` would send."""
        return prepare_stream(trajectory, self.joint_positions(), self.cfg, self.specs)

    def check_motion(self, trajectory: JointTrajectory) -> None:
        """The stream's checks (limits, speed between targets, TCP and flange in the workspace box)
        on the targets ``execute`` would send from the trajectory's start; nothing is read or sent."""
        check_planned(trajectory, self.cfg, self.specs)

    def _ensure_connected(self) -> None:
        self._require()
        if not (self.receive.isConnected() and self.control.isConnected()):
            self.reconnect()

    def _ensure_ready(self) -> None:
        self._raise_if_stopped("before motion")
        mode = int(self._call(self.receive.getRobotMode))
        if mode != ROBOT_MODE_RUNNING:
            raise NotConnectedError(f"UR arm at {self.cfg.host} is {robot_mode_name(mode)}, not RUNNING")
        if not self._call(self.control.isProgramRunning):
            # the controller-side watchdog (or a stop) ended the control script while the arm was
            # idle; re-uploading it is safe here: nothing moves until the next servoJ
            with self._lock:
                if self._call(self.control.reuploadScript):
                    self._call(self.control.setWatchdog, self.cfg.robot_watchdog_min_hz)
        if not self._call(self.control.isProgramRunning):
            raise NotConnectedError(
                f"UR arm at {self.cfg.host}: the RTDE control script is not running (remote control on?)"
            )

    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        return self._execute(trajectory, None)

    def execute_guarded(self, trajectory: JointTrajectory, guard: ContactGuard) -> ExecutionResult:
        """Stream with the controller's contact detection on (in the motion's direction, in the base
        frame) and the TCP force watched: the first contact stops the stream there."""
        check_guard(guard)
        return self._execute(trajectory, guard)

    def _ensure_fresh(self) -> None:
        """A new RTDE package within ``data_stale_s`` before motion: the joints the trajectory is
        checked against (its start) are the arm's now, not a stalled receive thread's last."""
        fresh = RTDEFreshness(self.cfg.host, 1 << 30)  # only the stamp's checks: the limit is the time
        fresh.observe(float(self._call(self.receive.getTimestamp)), "before motion")
        first, deadline = fresh.last, time.monotonic() + self.cfg.data_stale_s
        while True:
            fresh.observe(float(self._call(self.receive.getTimestamp)), "before motion")
            if fresh.last != first:
                return
            if time.monotonic() > deadline:
                raise SensorError(
                    f"UR arm at {self.cfg.host}: no new RTDE data within {self.cfg.data_stale_s} s before motion "
                    f"(the controller's timestamp stays at {first:.4f} s): the joints read are stale"
                )
            time.sleep(0.0005)  # the controller publishes every 2-8 ms

    def _execute(self, trajectory: JointTrajectory, guard: ContactGuard | None) -> ExecutionResult:
        self._ensure_connected()
        self._ensure_fresh()
        stream = self.prepare(trajectory)  # raises InvalidTrajectoryError before anything is sent
        self._ensure_ready()
        self.last_stream = stream
        wd = self._watchdog
        assert wd is not None
        self._stop_requested.clear()
        if guard is not None:
            self._force_bias = self._resting_force(guard)
            d = np.zeros(6)
            if guard.direction is not None:
                d[:3] = self.T_world_base[:3, :3].T @ np.asarray(guard.direction, float)
            self._call(self.control.startContactDetection, d.tolist())
        try:
            with _no_gc_pauses():
                t_start = time.monotonic()
                wd.start_stream()
                max_err, contact = self._stream(stream, wd, guard)
        finally:
            if guard is not None:
                with contextlib.suppress(Exception):  # in a stop the script is gone: nothing to stop
                    self.control.stopContactDetection()
        final = self.joint_positions()
        interrupted = self._stop_requested.is_set()
        return ExecutionResult(
            completed=not interrupted and contact is None,
            stop_reason=f"contact: {contact.where}" if contact else ("stopped by stop()" if interrupted else None),
            max_tracking_error=max_err,
            final_positions=final,
            duration=time.monotonic() - t_start,
            contact=contact,
        )

    def speed_fraction(self) -> float:
        """The controller's speed now: the pendant's slider (target speed fraction) times its runtime
        scaling, in [0, 1]. Anything else (NaN included) is an error: it must never pass a check."""
        self._require()
        slider = float(self._call(self.receive.getTargetSpeedFraction))
        runtime = float(self._call(self.receive.getSpeedScaling))
        f = slider * runtime
        if not (0.0 <= slider <= 1.0 and 0.0 <= runtime <= 1.0 and np.isfinite(f)):
            raise HardwareError(
                f"UR arm at {self.cfg.host}: speed slider {slider!r} x speed scaling {runtime!r} is not in [0, 1]"
            )
        return f

    def _stream(
        self, stream: ServoStream, wd: ServoWatchdog, guard: ContactGuard | None = None
    ) -> tuple[float, ContactEvent | None]:
        """Stream the targets (``_servo_loop``) holding the control lock; whatever happens, the arm
        gets a servoStop. Returns the largest tracking error (rad) and the contact that stopped it."""
        stopped = False
        try:
            with self._lock:
                max_err, contact = self._servo_loop(stream, wd, guard)
                self._call(self.control.servoStop, self.cfg.servo_stop_deceleration)
                stopped = True
        finally:
            wd.end_stream()
            if not (stopped or wd.tripped):  # a tripped watchdog has sent servoStop already
                self._quiet_servo_stop()
        return max_err, contact

    def _resting_force(self, guard: ContactGuard) -> FloatArray:
        """The TCP force before a guarded motion, at rest: a UR's reads an offset there (a payload or
        centre of gravity set off by 1 kg reads about 10 N, a sensor drifts), which the guard would
        otherwise take for contact (or, the other way, hide part of one). One above the guard's
        force is doubt (the payload setting, or the tool already pressing): refused before motion."""
        f0 = np.asarray(self._call(self.receive.getActualTCPForce), float)[:3]
        if not np.all(np.isfinite(f0)):
            raise SensorError(f"UR arm at {self.cfg.host}: TCP force reading {f0.tolist()} before the guarded motion")
        if float(np.linalg.norm(f0)) > guard.force:
            raise SensorError(
                f"UR arm at {self.cfg.host}: the TCP force reads {np.linalg.norm(f0):.1f} N at rest, above the "
                f"guard's {guard.force:g} N: check the payload and centre of gravity set on the pendant (or "
                "what the tool touches) before a guarded motion"
            )
        return f0

    def _felt(self, guard: ContactGuard, k: int, s: float, last: int, dt: float) -> ContactEvent | None:
        """A contact the controller detected, or a TCP force the guard stops at (against the motion
        above its force, any way above its ``max_force``), as a ContactEvent."""
        detected = bool(self._call(self.control.readContactDetection))
        f_base = np.asarray(self._call(self.receive.getActualTCPForce), float)[:3]
        if not np.all(np.isfinite(f_base)):  # a broken force reading is no contact: the stream stops
            raise SensorError(f"UR arm at {self.cfg.host}: TCP force reading {f_base.tolist()} at target {k}")
        f_base = f_base - self._force_bias  # what the motion adds to the reading at rest
        vec = self.T_world_base[:3, :3] @ f_base
        f = float(np.linalg.norm(f_base))
        if not (detected or guard.trips(f, vec)):
            return None
        why = "the controller detected contact" if detected else f"TCP force {f:.1f} N"
        why += f", {guard.against_motion(vec):.0f} N against the motion"
        return ContactEvent(int(s), k * dt, min(1.0, s / max(last, 1)), f, why)

    def _servo_loop(
        self, stream: ServoStream, wd: ServoWatchdog, guard: ContactGuard | None = None
    ) -> tuple[float, ContactEvent | None]:
        """One servoJ per period along the checked targets, the safety state and the tracking error
        checked every period. Each period advances along the targets by the controller's speed
        fraction (a slider at 30% walks the same checked path at 30% speed)."""
        c, cfg, dt = self.control, self.cfg, stream.dt
        lag = max(1, int(np.ceil(cfg.tracking_lag_s / dt)))
        targets, last = stream.positions, len(stream) - 1
        sent = np.empty((lag + 1, targets.shape[1]))  # ring buffer of the last targets sent
        max_err, s, k, paused = 0.0, 0.0, 0, 0.0
        fresh = RTDEFreshness.for_rate(cfg.host, cfg.data_stale_s, dt)
        while not (wd.tripped or self._stop_requested.is_set()):
            t_cycle = c.initPeriod()
            i = min(int(s), last)
            q = targets[i] + (s - i) * (targets[min(i + 1, last)] - targets[i])
            ok = self._call(c.servoJ, q.tolist(), 0.0, 0.0, dt, cfg.servo_lookahead_s, cfg.servo_gain)
            self._call(c.kickWatchdog)
            # first: every other reading of this period comes from the package this stamp dates
            fresh.observe(float(self._call(self.receive.getTimestamp)), f"at target {k} ({s:.0f} of {last})")
            if not ok or self.safety_state() is not SafetyState.NORMAL:
                self._raise_if_stopped(f"during the trajectory (servo target {k}, {s:.0f} of {last})")
                if wd.tripped:
                    break
                raise HardwareError(f"UR arm at {cfg.host}: servoJ refused at target {k} ({s:.0f} of {last})")
            mode = int(self._call(self.receive.getRobotMode))
            if mode != ROBOT_MODE_RUNNING:  # powered off, idle, booting: the controller stopped the arm
                raise SafetyStopError(
                    f"UR arm at {cfg.host}: {robot_mode_name(mode)} during the trajectory "
                    f"(target {k}, {s:.0f} of {last})",
                    kind="safeguard",
                )
            sent[k % (lag + 1)] = q
            actual = np.asarray(self._call(self.receive.getActualQ), dtype=float)
            err = float(np.min(np.max(np.abs(sent[: min(k + 1, lag + 1)] - actual), axis=1)))
            max_err = max(max_err, err)
            if not (err <= cfg.max_tracking_error):  # NaN fails too
                raise TrackingError(
                    f"UR arm at {cfg.host}: tracking error {err:.4f} rad at target {k} "
                    f"exceeds {cfg.max_tracking_error} rad"
                )
            wd.kick()
            if guard is not None and (contact := self._felt(guard, k, s, last, dt)) is not None:
                return max_err, contact
            c.waitPeriod(t_cycle)
            if s >= last:
                break
            f = self.speed_fraction()
            paused = paused + dt if f <= 0.0 else 0.0
            if paused > cfg.speed_pause_timeout_s:
                raise DeviceTimeoutError(
                    f"UR arm at {cfg.host}: paused (speed slider or scaling at 0) for {paused:.1f} s "
                    f"(limit hardware.ur.speed_pause_timeout_s = {cfg.speed_pause_timeout_s} s)"
                )
            s, k = min(float(last), s + f), k + 1
        if wd.tripped:
            raise WatchdogStopError(
                f"UR arm at {cfg.host}: the control loop stalled for {wd.stall_s:.3f} s "
                f"(limit {cfg.watchdog_timeout_s} s); the watchdog stopped the arm"
            )
        return max_err, None

    def unlock_protective_stop(self) -> None:
        """Release a protective stop through the dashboard server (the operator's 'unlock'), then
        start the control script again. An emergency stop is refused: only a person may release it."""
        state = self.safety_state()
        if state is SafetyState.NORMAL:
            return
        mode = int(self._call(self.receive.getSafetyMode))
        if state is SafetyState.EMERGENCY_STOP or mode != SAFETY_PROTECTIVE_STOP:
            raise SafetyStopError(
                f"UR arm at {self.cfg.host}: {safety_mode_name(mode)}; only a person may release it",
                kind="emergency" if state is SafetyState.EMERGENCY_STOP else "safeguard",
            )
        dash = self._dashboard_factory(self.cfg.host)
        try:
            dash.connect()
            dash.unlockProtectiveStop()
            dash.closeSafetyPopup()
        except RuntimeError as exc:  # the dashboard's refusal ("... until 5s after occurrence") or no link
            raise SafetyStopError(f"UR arm at {self.cfg.host}: the unlock was refused: {exc}") from None
        finally:
            with contextlib.suppress(Exception):
                dash.disconnect()
        # the dashboard replies "Protective stop releasing"; the RTDE safety mode follows packages later
        settle_until = time.monotonic() + self.cfg.unlock_settle_s
        while (state := self.safety_state()) is not SafetyState.NORMAL and time.monotonic() < settle_until:
            time.sleep(0.01)
        if state is not SafetyState.NORMAL:
            raise SafetyStopError(
                f"UR arm at {self.cfg.host}: still stopped {self.cfg.unlock_settle_s:g} s after the unlock "
                f"(hardware.ur.unlock_settle_s): {state.name}"
            )
        with self._lock:
            if self._call(self.control.reuploadScript):
                self._call(self.control.setWatchdog, self.cfg.robot_watchdog_min_hz)

    def stop(self) -> None:
        """Safe from any thread: a streaming ``execute`` ends at its next period with servoStop
        (and returns ``completed=False``); an idle arm gets stopJ."""
        self._require()
        self._stop_requested.set()
        if self._lock.acquire(timeout=0.05):
            try:
                self._call(self.control.stopJ, self.cfg.stop_deceleration, False)
            finally:
                self._lock.release()
        else:  # a trajectory is streaming in another thread: stop it now, the loop ends itself
            self._quiet_servo_stop()

    def close(self) -> None:
        self.disconnect()

    def _quiet_servo_stop(self) -> None:
        # in a protective stop the script is gone and the arm already stopped: errors are expected
        with contextlib.suppress(Exception):
            self.control.servoStop(self.cfg.servo_stop_deceleration)

    def _emergency_servo_stop(self) -> None:
        self._quiet_servo_stop()
