"""Simulated UR5 arm: joint position control at the sim rate along a time-parameterised trajectory.

Each physics step commands the trajectory interpolated to that instant (cubic Hermite on the
samples' positions and velocities), measures tracking error, and checks contacts: a robot link
pressing on the table, bin, pedestal or an object not named by ``allow_contact`` harder than
``sim.contact_force_limit`` triggers a protective stop (``SafetyStopError``), as a real UR's force
monitoring would. Contacts between the fingers and allowed bodies (the object being grasped) pass,
and so does any contact with an object that touches nothing but the robot (it is carried: only
its weight loads the arm).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable

import numpy as np
import pybullet as p

from robots import description as D
from robots.errors import InvalidTrajectoryError, SafetyStopError, TrackingError
from robots.hal import Arm
from robots.settings import CellSettings
from robots.sim.world import ARM_EFFORTS, ARM_KD, ARM_KP, SimWorld
from robots.trajectory_check import check_guard
from robots.types import (
    ArmSpecs,
    ContactEvent,
    ContactGuard,
    ExecutionResult,
    FloatArray,
    JointTrajectory,
    SafetyState,
)

SETTLE_TOLERANCE = 1e-3  # rad; after the last sample the arm settles to within this (at most SETTLE_MAX_S)
SETTLE_MAX_S = 0.25
STOP_BACKOFF_S = 0.1


def hermite(times: FloatArray, q: FloatArray, qd: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Cubic Hermite interpolation of (q, qd) samples at times ``t`` (clipped to the range)."""
    t = np.clip(t, times[0], times[-1])
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    h = (times[k + 1] - times[k])[:, None]
    s = ((t - times[k])[:, None]) / h
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    pos = h00 * q[k] + h10 * h * qd[k] + h01 * q[k + 1] + h11 * h * qd[k + 1]
    d00, d10, d01, d11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s
    vel = (d00 * q[k] + d10 * h * qd[k] + d01 * q[k + 1] + d11 * h * qd[k + 1]) / h
    return pos, vel


class SimArm(Arm):
    def __init__(self, world: SimWorld, config: CellSettings) -> None:
        self.world = world
        self.config = config
        scale = float(config.robot.velocity_scale)
        self.specs = ArmSpecs(
            joint_names=D.ARM_JOINTS,
            lower_limits=np.array(D.ARM_LOWER_LIMITS),
            upper_limits=np.array(D.ARM_UPPER_LIMITS),
            velocity_limits=np.array(D.ARM_VELOCITY_LIMITS) * scale,
            acceleration_limits=np.array(config.robot.acceleration_limits, dtype=float),
            control_rate_hz=1.0 / world.time_step,
            feels_contact=True,  # from the contact forces on the gripper and wrist
            unlock_wait_s=0.0,  # the simulator needs no wait before an unlock
        )
        self.contact_force_limit = float(config.sim.contact_force_limit)
        # what a force sensor at the flange feels: the last wrist link (the child link of the last arm
        # joint, which has the joint's index in PyBullet) and everything mounted after it (tool
        # flange, the gripper's base and palm, fingers, pads): in a serial chain, the higher indices
        wrist = world.arm_joints[-1]
        self._felt_links = {i for i in world.link_index.values() if i >= wrist}
        self._allowed: set[int] = set()
        self._state = SafetyState.NORMAL
        self._hold = world.arm_state()[0]
        # stop() from another thread (a supervisor's watchdog, an operator) while a trajectory is
        # tracked: PyBullet is not to be called from two threads, so the tracking loop holds itself
        self._tracking_thread: int | None = None
        self._stop_requested = threading.Event()
        world.add_state_hook(self._save, self._load)

    # ------------------------------------------------------------------ state
    def _save(self) -> object:
        return (self._hold.copy(), self._state)

    def _load(self, value: object) -> None:
        hold, state = value  # type: ignore[misc]
        self._hold, self._state = np.array(hold), state
        self.world.hold_arm(self._hold)

    def joint_positions(self) -> FloatArray:
        return self.world.arm_state()[0]

    def joint_velocities(self) -> FloatArray:
        return self.world.arm_state()[1]

    def tcp_pose(self) -> FloatArray:
        return self.world.link_pose(D.TCP_LINK)

    def safety_state(self) -> SafetyState:
        return self._state

    def reset_safety(self) -> None:
        """Unlock a protective stop (the operator's 'unlock' on the teach pendant)."""
        self._state = SafetyState.NORMAL

    def unlock_protective_stop(self) -> None:
        if self._state is SafetyState.EMERGENCY_STOP:
            raise SafetyStopError("the arm is in an emergency stop: only a person may release it", kind="emergency")
        self.reset_safety()

    def allow_contact(self, body_ids: Iterable[int]) -> None:
        """Bodies the fingers may touch (e.g. the object being grasped) without a protective stop."""
        self._allowed.update(int(b) for b in body_ids)

    def clear_allowed_contacts(self) -> None:
        self._allowed.clear()

    @property
    def allowed_contacts(self) -> frozenset[int]:
        return frozenset(self._allowed)

    def stop(self) -> None:
        """Safe from any thread: a trajectory being tracked in another thread ends at its next
        physics step (``completed=False``); an idle arm holds where it stands."""
        tracking = self._tracking_thread
        if tracking is not None and tracking != threading.get_ident():
            self._stop_requested.set()
            return
        self._hold = self.joint_positions()
        self.world.hold_arm(self._hold)

    def move_to(self, q: FloatArray) -> None:
        """Teleport (tests and scene set-up only: no dynamics, no checks)."""
        self.world.set_arm_positions(np.asarray(q, dtype=float))
        self._hold = np.asarray(q, dtype=float).copy()

    # ------------------------------------------------------------------ contacts
    def _fixtures(self) -> dict[int, str]:
        w = self.world
        return {w.table_id: "table", w.bin_id: "bin", w.pedestal_id: "pedestal", w.floor_id: "floor"}

    def _carried(self, body: int) -> bool:
        """The object moves (it has mass) and touches nothing but the robot: it hangs on the gripper
        (a cup left on a finger after the release). The forces between them are internal; a real
        arm's force monitoring feels the object's weight, not how hard the fingers pinch it."""
        w = self.world
        if not p.getDynamicsInfo(body, -1, physicsClientId=w.client)[0] > 0:
            return False  # a static body is fixed to the world, whatever it touches
        return all(cp[2] == w.robot for cp in p.getContactPoints(bodyA=body, physicsClientId=w.client))

    def unexpected_contact(self) -> str | None:
        """Describe the first robot contact that should stop the arm, or None. A contact with an
        object the robot alone carries is not one (``_carried``)."""
        w = self.world
        forces: dict[tuple[int, int], float] = {}
        for cp in p.getContactPoints(bodyA=w.robot, physicsClientId=w.client):
            other, link = cp[2], cp[3]
            if other == w.robot or other == w.pedestal_id and link in (-1, 0):
                continue
            if other in self._allowed and link in w.gripper_links:
                continue
            forces[(other, link)] = forces.get((other, link), 0.0) + cp[9]
        fixtures = self._fixtures()
        carried: dict[int, bool] = {}
        for (other, link), f in sorted(forces.items()):
            if not (f <= self.contact_force_limit):
                if other not in fixtures:
                    if other not in carried:
                        carried[other] = self._carried(other)
                    if carried[other]:
                        continue  # the gripper's own load: only its weight reaches the arm's joints
                names = {i: n for n, i in w.link_index.items()}
                what = fixtures.get(other)
                if what is None:
                    obj = next((o.name for o in w.objects if o.body_id == other), f"body {other}")
                    what = f"object {obj!r} (not allowed)"
                return f"robot link {names.get(link, link)!r} pressed on {what} with {f:.1f} N"
        return None

    def felt_contact(self) -> tuple[float, str, FloatArray]:
        """The normal force (N) on the gripper and wrist from anything else (objects, table, bin),
        summed; which link felt the most; and the net force vector on them (world, N): what a
        force/torque sensor at the flange would feel."""
        w = self.world
        total, per_link, vec = 0.0, {}, np.zeros(3)
        for cp in p.getContactPoints(bodyA=w.robot, physicsClientId=w.client):
            other, link = cp[2], cp[3]
            if other == w.robot or link not in self._felt_links:
                continue
            total += cp[9]
            per_link[link] = per_link.get(link, 0.0) + cp[9]
            vec += cp[9] * np.asarray(cp[7], float)  # the normal on B points from B onto the robot
        if not per_link:
            return 0.0, "", vec
        names = {i: n for n, i in w.link_index.items()}
        top = max(per_link, key=per_link.__getitem__)
        return total, f"{names.get(top, top)}", vec

    def _stopped_at_contact(
        self,
        times: FloatArray,
        t: float,
        force: float,
        link: str,
        vec: FloatArray,
        guard: ContactGuard,
        max_err: float,
        t0: float,
    ) -> ExecutionResult:
        sample = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1))
        where = f"{link} touched something, {guard.against_motion(vec):.0f} N against the motion"
        event = ContactEvent(sample, t, min(1.0, t / max(float(times[-1]), 1e-9)), force, where)
        q = self.world.arm_state()[0]
        return ExecutionResult(False, max_err, q, self.world.time - t0, f"contact: {event.where}", event)

    def _stopped(self, max_err: float, t0: float, why: str) -> ExecutionResult:
        """Brake to standstill where ``stop()`` found the arm (at most SETTLE_MAX_S), as a servoStop would."""
        w = self.world
        for _ in range(round(SETTLE_MAX_S / w.time_step)):
            if np.max(np.abs(w.arm_state()[1])) < SETTLE_TOLERANCE:
                break
            w.step(1)
        return ExecutionResult(False, max_err, w.arm_state()[0], w.time - t0, why)

    # ------------------------------------------------------------------ execution
    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        return self._track(trajectory, None)

    def execute_guarded(self, trajectory: JointTrajectory, guard: ContactGuard) -> ExecutionResult:
        check_guard(guard)
        return self._track(trajectory, guard)

    def _track(self, trajectory: JointTrajectory, guard: ContactGuard | None) -> ExecutionResult:
        if self._state is not SafetyState.NORMAL:
            raise SafetyStopError(f"arm is in {self._state.value}; reset_safety() first")
        if trajectory.joint_names and tuple(trajectory.joint_names) != D.ARM_JOINTS:
            raise InvalidTrajectoryError(f"joint names {trajectory.joint_names} do not match {D.ARM_JOINTS}")
        self.validate(trajectory)
        self._stop_requested.clear()  # a stop() asked for before this motion began is not about it
        self._tracking_thread = threading.get_ident()
        try:
            return self._follow(trajectory, guard)
        finally:
            self._tracking_thread = None

    def _follow(self, trajectory: JointTrajectory, guard: ContactGuard | None) -> ExecutionResult:
        w = self.world
        times = np.asarray(trajectory.times, dtype=float)
        q_s = np.asarray(trajectory.positions, dtype=float)
        qd_s = np.asarray(trajectory.velocities, dtype=float)
        n = max(1, math.ceil(times[-1] / w.time_step - 1e-9))
        q_ref, qd_ref = hermite(times, q_s, qd_s, np.arange(1, n + 1) * w.time_step)
        t0 = w.time
        max_err = 0.0
        joints, efforts = w.arm_joints, list(ARM_EFFORTS)
        for k in range(n):
            p.setJointMotorControlArray(
                w.robot,
                joints,
                p.POSITION_CONTROL,
                targetPositions=q_ref[k].tolist(),
                targetVelocities=qd_ref[k].tolist(),
                forces=efforts,
                positionGains=[ARM_KP] * 6,
                velocityGains=[ARM_KD] * 6,
                physicsClientId=w.client,
            )
            w.step(1)
            if self._stop_requested.is_set():
                self.stop()
                return self._stopped(max_err, t0, "stopped by stop()")
            q = w.arm_state()[0]
            err = float(np.max(np.abs(q - q_ref[k])))
            max_err = max(max_err, err)
            if guard is not None:
                force, link, vec = self.felt_contact()
                if guard.trips(force, vec):  # a guarded move stops here, before any protective stop
                    self.stop()
                    return self._stopped_at_contact(times, (k + 1) * w.time_step, force, link, vec, guard, max_err, t0)
            reason = self.unexpected_contact()
            if reason is not None:
                # like a UR protective stop: halt, and relax the contact by backing off along the
                # path (to where the reference was STOP_BACKOFF_S earlier) so that it can be unlocked
                back = q_ref[max(0, k - round(STOP_BACKOFF_S / w.time_step))] if k else q_s[0]
                self._hold = np.asarray(back, dtype=float).copy()
                w.hold_arm(self._hold)
                w.step(round(STOP_BACKOFF_S / w.time_step))
                self._state = SafetyState.PROTECTIVE_STOP
                raise SafetyStopError(f"protective stop at t={w.time - t0:.3f}s: {reason}")
            if not (err <= self.specs.max_tracking_error):  # NaN fails too
                self.stop()
                raise TrackingError(
                    f"tracking error {err:.4f} rad exceeds {self.specs.max_tracking_error} rad at t={w.time - t0:.3f}s"
                )
        self._hold = q_s[-1].copy()
        w.hold_arm(self._hold)
        for _ in range(round(SETTLE_MAX_S / w.time_step)):
            if np.max(np.abs(w.arm_state()[0] - self._hold)) < SETTLE_TOLERANCE:
                break
            w.step(1)
        q_end = w.arm_state()[0]
        return ExecutionResult(
            completed=True,
            max_tracking_error=max_err,
            final_positions=q_end,
            duration=w.time - t0,
        )
