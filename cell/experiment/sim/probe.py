"""The simulator's truth at each stage of an attempt, for the failure taxonomy
(``cell.experiment.failure_classes``, docs/failures.md). Experiment layer only: the supervisor
never sees it.

The probe samples the world after every few physics steps (a step hook) while an attempt runs:
which robot links press on which bodies, where the target is, whether the fingers hold it. The
stages come from the supervisor's transitions (``observe``) and from the gripper's commands
(``ProbedGripper``: the close begins, the close ends, the first open after it is the release)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pybullet as p

from cell.experiment.failure_classes import AttemptEvidence, Thresholds
from robots import description as D
from robots.hal import Gripper
from robots.types import GripperResult

if TYPE_CHECKING:
    from robots.sim.world import SimWorld

SAMPLE_EVERY = 4  # physics steps between samples in the lift and transit (60 Hz at 240 Hz); every
# step before and during the close (a press that stops the arm lasts a few steps)
IDLE, APPROACH, CLOSING, LIFT, TRANSIT = "idle", "approach", "closing", "lift", "transit"
HELD_FORCE = 0.5  # N: finger links on the target at least this strong hold it
TH = Thresholds()


class AttemptProbe:
    """Evidence of the current attempt (``evidence``), gathered from PLAN's choice to the release."""

    def __init__(self, world: SimWorld, stroke: float) -> None:
        self.world = world
        self.stroke = float(stroke)
        names = {i: n for n, i in world.link_index.items()}
        self.finger_links = {i for i, n in names.items() if "finger" in n or "knuckle" in n}
        self.link_names = names
        self.phase = IDLE
        self.evidence = AttemptEvidence(stroke=self.stroke)
        self._target: int | None = None
        self._start: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}
        self._t0 = 0.0
        self._tcp_close_z: float | None = None
        self._grip_in_target: np.ndarray | None = None
        self._steps = 0
        world.add_step_hook(self._on_step)

    # --- the attempt's stages ------------------------------------------------------------------
    def begin(self) -> None:
        """An attempt begins (after PERCEIVE): every object's pose now is its start."""
        self.phase, self._target, self._tcp_close_z, self._grip_in_target = IDLE, None, None, None
        self.evidence = AttemptEvidence(stroke=self.stroke)
        self._start = {}
        for o in self.world.objects:
            pos, quat = p.getBasePositionAndOrientation(o.body_id, physicsClientId=self.world.client)
            lo = self.world.aabb(o.body_id)[0]
            self._start[o.body_id] = (np.array(pos), np.array(quat), float(lo[2]))

    def target_chosen(self, name: str | None) -> None:
        """PLAN chose a grasp on ``name`` (the object nearest it): the approach begins."""
        body = next((o.body_id for o in self.world.objects if o.name == name), None)
        self._target = body
        self.evidence.target = name
        self.phase, self._t0 = (APPROACH if body is not None else IDLE), self.world.time

    def close_begins(self) -> None:
        if self._target is None or self.phase != APPROACH:
            return
        self._moved(final=True)
        self.evidence.between_jaws = self.between_jaws()
        self.phase = CLOSING

    def close_ends(self, result: GripperResult) -> None:
        if self._target is None or self.phase != CLOSING:
            return
        ev = self.evidence
        ev.closed = True
        ev.width_after_close = float(result.width)
        force = self._finger_force()
        ev.grip_force = round(force, 2)
        ev.finger_contact_after_close = force >= HELD_FORCE
        self._tcp_close_z = self._tcp_z()
        self._grip_in_target = self._tcp_in_target()
        self.phase = LIFT

    def grasp_ended(self, outcome: str, reason: str) -> None:
        """GRASP's transition: the lift is over (or the grasp stopped earlier)."""
        self.evidence.grasp_outcome, self.evidence.stop_reason = outcome, reason[:200] or None
        if self._target is not None and self.evidence.closed:
            self._after_lift()
        if outcome != "ok":
            self.phase = IDLE

    def verified(self, holding_label: bool, verify_holding: bool | None = None) -> None:
        """VERIFY's transition: the state after its hold; the transit begins when it held (by the
        label). ``verify_holding``: what VERIFY itself decided from the robot's signals."""
        if self._target is None or not self.evidence.closed:
            return
        self._after_lift()
        self.evidence.verify_holding = verify_holding
        self.phase = TRANSIT if holding_label else IDLE

    def opened(self) -> None:
        """The gripper opens: after a close, this is the release (or the recovery's open)."""
        if self.phase == TRANSIT and self._target is not None:
            self.evidence.held_at_release = self._finger_force() >= HELD_FORCE
        if self.phase in (LIFT, TRANSIT):
            self.phase = IDLE

    def end(self) -> AttemptEvidence:
        self.phase = IDLE
        return self.evidence

    # --- what the world says -------------------------------------------------------------------
    def _on_step(self) -> None:
        if self.phase == IDLE or self._target is None:
            return
        self._steps += 1
        if self.phase in (APPROACH, CLOSING):
            self._presses()
            if self.phase == APPROACH:
                self._moved(final=False)
        elif self._steps % SAMPLE_EVERY:
            return
        elif self.phase == LIFT:
            if self._finger_force() >= HELD_FORCE:
                self.evidence.lost_in_lift_at = None  # a contact that flickers is not lost
            elif self.evidence.lost_in_lift_at is None:
                rise = self._tcp_z() - (self._tcp_close_z or 0.0)
                self.evidence.lost_in_lift_at = round(max(0.0, rise), 4)
        elif self.phase == TRANSIT and not self.evidence.lost_in_transit:
            self.evidence.lost_in_transit = self._finger_force() < HELD_FORCE

    def _contacts(self) -> list[tuple[int, int, float]]:
        """(other body, robot link, normal force) of every contact of the robot now."""
        w = self.world
        return [(cp[2], cp[3], float(cp[9])) for cp in p.getContactPoints(bodyA=w.robot, physicsClientId=w.client)]

    def _finger_force(self) -> float:
        return sum(f for b, link, f in self._contacts() if b == self._target and link in self.finger_links)

    def _presses(self) -> None:
        """Palm/wrist on the target and the hand on a neighbour, before and during the close."""
        ev, t = self.evidence, self.world.time - self._t0
        palm, others = 0.0, {}
        for body, link, f in self._contacts():
            if body == self._target and link not in self.finger_links:
                palm += f
            elif body != self._target and body in self._start:
                others[body] = others.get(body, 0.0) + f
        if palm > ev.palm_force:
            ev.palm_force = round(palm, 2)
            if ev.palm_t is None and palm >= TH.force:
                ev.palm_t = round(t, 3)
        if self.phase == APPROACH and others:
            body, f = max(others.items(), key=lambda kv: kv[1])
            if f > ev.neighbour_force:
                ev.neighbour_force = round(f, 2)
                ev.neighbour = next((o.name for o in self.world.objects if o.body_id == body), None)
                if ev.neighbour_t is None and f >= TH.force:
                    ev.neighbour_t = round(t, 3)

    def _moved(self, final: bool) -> None:
        """How far the target moved (and turned) since the attempt began."""
        start = self._start.get(self._target)  # type: ignore[arg-type]
        if start is None:
            return
        pos, quat = p.getBasePositionAndOrientation(self._target, physicsClientId=self.world.client)
        d = float(np.linalg.norm(np.array(pos) - start[0]))
        dot = min(1.0, abs(float(np.dot(np.array(quat), start[1]))))
        turned = float(np.degrees(2.0 * np.arccos(dot)))
        ev = self.evidence
        if ev.moved_t is None and (d >= TH.moved or turned >= TH.turned):
            ev.moved_t = round(self.world.time - self._t0, 3)
        if final:
            ev.moved_before_close, ev.turned_before_close = round(d, 4), round(turned, 1)

    def _tcp_in_target(self) -> np.ndarray:
        """The TCP in the target's frame (fixed while the grip holds, turning included)."""
        T = self.world.object_pose(self._target)  # type: ignore[arg-type]
        tcp = self.world.link_pose("tcp")[:3, 3]
        return T[:3, :3].T @ (tcp - T[:3, 3])

    def _tcp_z(self) -> float:
        return float(self.world.link_pose("tcp")[2, 3])

    def _after_lift(self) -> None:
        ev, w = self.evidence, self.world
        ev.held_after_lift = self._finger_force() >= HELD_FORCE
        lo = w.aabb(self._target)[0]  # type: ignore[arg-type]
        pos = p.getBasePositionAndOrientation(self._target, physicsClientId=w.client)[0]
        start = self._start.get(self._target)  # type: ignore[arg-type]
        ev.target_risen = round(float(pos[2]) - float(start[0][2]), 4) if start is not None else None
        if self._tcp_close_z is not None:
            ev.tcp_risen = round(self._tcp_z() - self._tcp_close_z, 4)
        if self._grip_in_target is not None:  # where on the target the grip is, against the close
            ev.slid_in_grip = round(float(np.linalg.norm(self._tcp_in_target() - self._grip_in_target)), 4)
        ev.clearance_after_lift = round(float(lo[2]) - float(w.table_height), 4)  # the box's: coarse when turned
        table = p.getContactPoints(bodyA=self._target, bodyB=w.table_id, physicsClientId=w.client)
        ev.touching_table_after_lift = bool(table)

    def between_jaws(self) -> bool:
        """Is the target between the pads now? Rays from one pad's inner face to the other's, over
        the pads' area (3 x 3), hit it first."""
        w = self.world
        left, right = w.pad_positions()
        axis = right - left
        n = float(np.linalg.norm(axis))
        if n < 1e-6:
            return False
        axis /= n
        approach = w.link_pose("tcp")[:3, 0]
        approach = approach - axis * float(np.dot(approach, axis))
        approach /= max(float(np.linalg.norm(approach)), 1e-9)
        lateral = np.cross(axis, approach)
        half_t = D.PAD_SIZE[1] / 2 + 0.001
        starts, ends = [], []
        for a in (-0.4, 0.0, 0.4):
            for b in (-0.4, 0.0, 0.4):
                off = approach * a * D.PAD_SIZE[2] + lateral * b * D.PAD_SIZE[0]
                starts.append((left + axis * half_t + off).tolist())
                ends.append((right - axis * half_t + off).tolist())
        hits = p.rayTestBatch(starts, ends, physicsClientId=w.client)
        return any(h[0] == self._target for h in hits)


class ProbedGripper(Gripper):
    """The simulated gripper, its commands told to the probe first (explicit forwarding: the
    supervisor drives it as the gripper it wraps)."""

    def __init__(self, inner: Gripper, probe: AttemptProbe) -> None:
        self.inner, self.probe = inner, probe
        self.specs = inner.specs

    def open(self, width: float | None = None, speed: float | None = None) -> GripperResult:
        self.probe.opened()
        return self.inner.open(width, speed)

    def close(self, speed: float | None = None, force: float | None = None) -> GripperResult:
        self.probe.close_begins()
        result = self.inner.close(speed, force)
        self.probe.close_ends(result)
        return result

    def width(self) -> float:
        return self.inner.width()

    def move_to_width(self, width: float, speed: float | None = None, force: float | None = None) -> GripperResult:
        return self.inner.move_to_width(width, speed, force)  # type: ignore[attr-defined]

    def move_to_angle(self, target: float, speed: float | None = None, force: float | None = None) -> GripperResult:
        return self.inner.move_to_angle(target, speed, force)  # type: ignore[attr-defined]
