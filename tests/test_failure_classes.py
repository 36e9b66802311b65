"""The failure taxonomy (docs/failures.md): each class produced on purpose in the simulator by a
scripted grasp, watched by the experiment's probe (``cell.experiment.sim.probe``) as a round's
attempt is, and classified from what it saw. Real PyBullet, primitives only (a few s each)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pybullet as p
import pytest

from cell.config import CellConfig
from cell.experiment.failure_classes import CLASSES, AttemptEvidence, classify, failure_row
from cell.experiment.sim.oracle import SimGroundTruth
from cell.experiment.sim.probe import ProbedGripper
from cell.planning.kinematics import Kinematics
from robots.errors import SafetyStopError, TrackingError
from robots.sim.backend import make_backend
from robots.sim.objects import ObjectSpec, find_object, list_objects
from robots.sim.scripted import joint_move, top_down_pose
from robots.types import ContactGuard

CENTRE = (0.5, -0.05)


@pytest.fixture(scope="module")
def kin(cell):  # type: ignore[no-untyped-def]
    return Kinematics(T_world_base=cell.world.T_world_base)


@pytest.fixture
def rig(kin):  # type: ignore[no-untyped-def]
    """A fresh simulated cell (a round's: nothing left from a stop before) whose gripper the probe
    hears, its oracle (with the probe), and IK."""
    cell = make_backend(CellConfig())
    oracle = SimGroundTruth(cell, CellConfig())
    cell.gripper = ProbedGripper(cell.gripper, oracle.probe)
    yield cell, oracle, kin
    cell.close()


def _spec(name: str, **kw: float) -> ObjectSpec:
    return replace(find_object(list_objects("primitives"), name), **kw)


class Attempt:
    """One scripted attempt, told to the probe in the order a round's observer tells it."""

    def __init__(self, rig, objects: list[tuple[ObjectSpec, tuple[float, float]]]) -> None:  # type: ignore[no-untyped-def]
        self.cell, self.oracle, self.kin = rig
        w = self.cell.world
        w.clear_objects()
        self.cell.arm.reset_safety()
        self.cell.arm.clear_allowed_contacts()
        self.cell.arm.move_to(np.asarray(w.config.robot.home))
        self.cell.gripper.open()
        self.bodies = [w.add_object(s, (xy[0], xy[1], 0.06)).body_id for s, xy in objects]
        w.step(240)  # settle on the table
        self.target = w.objects[0]
        self.oracle.mark(None)  # PERCEIVE
        self.oracle.probe.target_chosen(self.target.name)  # PLAN chose a grasp on it
        self.cell.arm.allow_contact([self.target.body_id])  # the approach: the fingers may touch it
        self.stopped: str | None = None
        self.why = ""

    def centre(self) -> np.ndarray:
        return self.cell.world.object_pose(self.target.body_id)[:3, 3]

    def move(self, T: np.ndarray, duration: float = 1.0) -> bool:
        """IK and a joint move to TCP pose T; False when the arm stopped (``stopped`` says how)."""
        arm = self.cell.arm
        q = self.kin.ik(T, arm.joint_positions())
        assert q, f"no IK for {np.round(T[:3, 3], 3)}"
        try:
            res = arm.execute(joint_move(arm.joint_positions(), np.asarray(q[0]), arm.specs, min_duration=duration))
        except SafetyStopError as exc:  # GRASP's protective_stop outcome
            self.stopped, self.why = "protective_stop", str(exc)
            return False
        except TrackingError as exc:  # a FAULT in a round
            self.stopped, self.why = "fault", str(exc)
            return False
        return res.completed

    def close(self) -> None:
        if not self.stopped:  # GRASP closes only after an approach that ran
            self.cell.gripper.close()

    def finish(self, lift: float = 0.10, hold: float = 0.5) -> tuple[str | None, AttemptEvidence]:
        """Lift (unless stopped), end GRASP and VERIFY as the observer would; the class."""
        probe, T = self.oracle.probe, self.cell.arm.tcp_pose()
        if not self.stopped and probe.evidence.closed:
            up = np.array(T, float)
            up[2, 3] += lift
            self.move(up)
        probe.grasp_ended(self.stopped or "ok", self.why or "scripted")
        held = False
        if not self.stopped:
            self.cell.clock.sleep(hold)  # VERIFY's hold
            held = self.oracle.label_held(None)[0]
            probe.verified(held)
        ev = probe.end()
        return classify(ev, held, delivered=False), ev


def _top(xy: np.ndarray | tuple[float, float], z: float, yaw: float = 0.0) -> np.ndarray:
    return top_down_pose([xy[0], xy[1], z], yaw)


def _approach(a: Attempt, xy, z: float, yaw: float = 0.0) -> bool:  # type: ignore[no-untyped-def]
    """Above (10 cm), then down to TCP height z."""
    a.move(_top(xy, z + 0.10, yaw), duration=1.5)
    return a.move(_top(xy, z, yaw))


def test_closed_on_nothing(rig) -> None:  # type: ignore[no-untyped-def]
    a = Attempt(rig, [(_spec("cube_40"), CENTRE)])
    c = a.centre()
    _approach(a, (c[0] + 0.08, c[1]), 0.05)  # 8 cm beside the cube
    a.close()
    cls, ev = a.finish()
    assert cls == "closed_on_nothing", ev
    assert ev.between_jaws is False and ev.width_after_close is not None and ev.width_after_close < 0.005


def test_wider_than_opening(rig) -> None:  # type: ignore[no-untyped-def]
    # a box 83 mm across (the stroke is 85), heavy and slippery: the pads straddle it, stop at
    # once, and the lift loses it
    a = Attempt(rig, [(_spec("cube_50", scale=1.66, mass=0.8, friction=0.005), CENTRE)])
    c = a.centre()
    _approach(a, c[:2], 0.05)
    a.close()
    cls, ev = a.finish()
    assert cls == "wider_than_opening", ev
    assert ev.finger_contact_after_close and ev.width_after_close > 0.08


def test_slipped_in_lift(rig) -> None:  # type: ignore[no-untyped-def]
    # a heavy, slippery cube: the grip holds it on the table and loses it as the arm lifts
    a = Attempt(rig, [(_spec("cube_50", mass=4.0, friction=0.1), CENTRE)])
    c = a.centre()
    _approach(a, c[:2], 0.035)
    a.close()
    cls, ev = a.finish()
    assert cls == "slipped_in_lift", ev
    assert ev.finger_contact_after_close and ev.lost_in_lift_at is not None and ev.lost_in_lift_at < 0.1


def test_knocked_before_close(rig) -> None:  # type: ignore[no-untyped-def]
    # the open hand sweeps along its closing axis into the cube, a finger pushes it away
    a = Attempt(rig, [(_spec("cube_40"), CENTRE)])
    c = a.centre()
    _approach(a, (c[0], c[1] + 0.10), 0.03, yaw=np.pi / 2)
    a.move(_top(c[:2], 0.03, yaw=np.pi / 2), duration=2.0)
    a.close()
    cls, ev = a.finish()
    assert cls == "knocked_before_close", ev
    assert ev.moved_before_close > 0.015


def test_palm_or_wrist_contact(rig) -> None:  # type: ignore[no-untyped-def]
    # a tall cylinder: the fingers straddle it but the palm comes down on its top
    a = Attempt(rig, [(_spec("cylinder_40x100", scale=1.7, mass=0.5), CENTRE)])
    c = a.centre()
    _approach(a, c[:2], 0.03)
    a.close()
    cls, ev = a.finish()
    assert cls == "palm_or_wrist_contact", ev
    assert ev.palm_force >= 2.0


def test_neighbour_collision(rig) -> None:  # type: ignore[no-untyped-def]
    # a second cube 5 cm away along the closing axis: a finger comes down on it
    a = Attempt(rig, [(_spec("cube_40"), CENTRE), (_spec("cube_40"), (CENTRE[0], CENTRE[1] + 0.05))])
    c = a.centre()
    _approach(a, c[:2], 0.03, yaw=np.pi / 2)
    a.close()
    cls, ev = a.finish()
    assert cls == "neighbour_collision", ev
    assert ev.neighbour == a.cell.world.objects[1].name and ev.neighbour_force >= 2.0


def test_protective_stop(rig) -> None:  # type: ignore[no-untyped-def]
    # beside the cube, the fingertips pressed into the table: the arm stops itself
    a = Attempt(rig, [(_spec("cube_40"), CENTRE)])
    c = a.centre()
    assert not _approach(a, (c[0] + 0.10, c[1]), -0.02)
    cls, ev = a.finish()
    assert cls == "protective_stop", ev
    assert not ev.closed


def test_squeezed_out_in_close(rig) -> None:  # type: ignore[no-untyped-def]
    # the pads close on a slippery cylinder 18 mm off its axis: it is between them, and pushed out
    a = Attempt(rig, [(_spec("cylinder_40x100", friction=0.1), CENTRE)])
    c = a.centre()
    _approach(a, (c[0], c[1] + 0.018), 0.08)
    a.close()
    cls, ev = a.finish()
    assert cls == "squeezed_out_in_close", ev
    assert ev.between_jaws and not ev.finger_contact_after_close


def test_approach_blocked(rig) -> None:  # type: ignore[no-untyped-def]
    # jaws open to only 20 mm, a guarded descent onto a 50 mm cube: the fingertips touch its top
    # and the approach stops there (GRASP's "contact" outcome); nothing was pressed, nothing moved
    a = Attempt(rig, [(_spec("cube_50"), CENTRE)])
    a.cell.gripper.move_to_width(0.02)
    c = a.centre()
    a.move(_top(c[:2], 0.15), duration=1.5)
    arm = a.cell.arm
    q = a.kin.ik(_top(c[:2], 0.03), arm.joint_positions())[0]
    traj = joint_move(arm.joint_positions(), np.asarray(q), arm.specs, min_duration=1.5)
    res = arm.execute_guarded(traj, ContactGuard(10.0, (0.0, 0.0, -1.0)))
    assert res.contact is not None
    a.oracle.probe.grasp_ended("contact", "guarded approach: contact")
    ev = a.oracle.probe.end()
    assert classify(ev, False, delivered=False) == "approach_blocked", ev


def test_lifted_but_touching_table(rig) -> None:  # type: ignore[no-untyped-def]
    # a 16 cm bar gripped lightly (5 N) near one end: it pivots in the grip as the arm lifts, its
    # other end stays on the table
    a = Attempt(rig, [(_spec("box_25x25x100", scale=1.6, mass=0.6), CENTRE)])
    w = a.cell.world
    flat = p.getQuaternionFromEuler([0, np.pi / 2, 0])  # lying along x
    p.resetBasePositionAndOrientation(a.target.body_id, [*CENTRE, 0.02], flat, physicsClientId=w.client)
    w.step(120)
    a.oracle.mark(None)
    a.oracle.probe.target_chosen(a.target.name)
    c = a.centre()
    _approach(a, (c[0] + 0.06, c[1]), 0.035, yaw=np.pi / 2)
    a.cell.gripper.close(force=5.0)
    cls, ev = a.finish()
    assert cls == "lifted_but_touching_table", ev
    assert ev.held_after_lift and ev.touching_table_after_lift


def test_dropped_in_transit(rig) -> None:  # type: ignore[no-untyped-def]
    a = Attempt(rig, [(_spec("cube_40", mass=0.2), CENTRE)])
    c = a.centre()
    _approach(a, c[:2], 0.035)
    a.close()
    T = np.array(a.cell.arm.tcp_pose(), float)
    T[2, 3] += 0.10
    a.move(T)
    probe = a.oracle.probe
    probe.grasp_ended("ok", "scripted")
    a.cell.clock.sleep(0.5)
    held = a.oracle.label_held(None)[0]
    assert held
    probe.verified(held)
    # on the way to the bin the grip gives (the fingers open to 60 mm: not the release)
    T[1, 3] += 0.10
    a.move(T)
    a.cell.gripper.move_to_width(0.06)
    a.cell.clock.sleep(0.5)
    ev = probe.end()
    assert classify(ev, True, delivered=False) == "dropped_in_transit", ev
    assert classify(ev, True, delivered=True) is None
    assert not ev.held_at_release  # the gripper never opened: the grip gave on the way


def _held_and_verified(rig, verify_holding: bool):  # type: ignore[no-untyped-def]
    """A cube closed on, lifted 10 cm, held (by the label) through VERIFY, whose own outcome is
    ``verify_holding``."""
    a = Attempt(rig, [(_spec("cube_40", mass=0.2), CENTRE)])
    _approach(a, a.centre()[:2], 0.035)
    a.close()
    T = np.array(a.cell.arm.tcp_pose(), float)
    T[2, 3] += 0.10
    a.move(T)
    a.oracle.probe.grasp_ended("ok", "scripted")
    a.cell.clock.sleep(0.5)
    held = a.oracle.label_held(None)[0]
    assert held
    a.oracle.probe.verified(held, verify_holding)
    return a, T


def test_let_go_after_verify(rig) -> None:  # type: ignore[no-untyped-def]
    # held, but VERIFY said missed: the recovery opens the gripper over the table
    a, _ = _held_and_verified(rig, verify_holding=False)
    a.cell.gripper.open()
    a.cell.clock.sleep(0.5)
    ev = a.oracle.probe.end()
    assert ev.verify_holding is False and ev.held_at_release
    assert classify(ev, True, delivered=False) == "let_go_after_verify", ev


def test_missed_the_bin(rig) -> None:  # type: ignore[no-untyped-def]
    # held to the release, but released 10 cm aside of where it was taken, far from the bin
    a, T = _held_and_verified(rig, verify_holding=True)
    T[1, 3] += 0.10
    a.move(T)
    a.cell.gripper.open()
    a.cell.clock.sleep(0.5)
    ev = a.oracle.probe.end()
    assert ev.verify_holding and ev.held_at_release and not ev.lost_in_transit
    assert classify(ev, True, delivered=False) == "missed_the_bin", ev
    assert classify(ev, True, delivered=True) is None


def test_the_rules_in_order() -> None:
    """The approach's events are ordered by time; a success has no class; nothing seen is other."""
    ev = AttemptEvidence(palm_force=10, palm_t=1.0, neighbour_force=10, neighbour_t=0.5, closed=True)
    assert classify(ev, False, False) == "neighbour_collision"
    ev.neighbour_t = 1.5
    assert classify(ev, False, False) == "palm_or_wrist_contact"
    assert classify(AttemptEvidence(), True, True) is None
    assert classify(AttemptEvidence(grasp_outcome="contact"), False, False) == "approach_blocked"
    assert classify(AttemptEvidence(grasp_outcome="fault"), False, False) == "other"
    done = AttemptEvidence(closed=True, finger_contact_after_close=True, width_after_close=0.03, held_after_lift=True)
    assert classify(done, False, False) == "other"
    row = failure_row(done, False, False)
    assert row is not None and row["class"] in CLASSES and "stroke" not in row


@pytest.mark.parametrize("floor", [0.0, None])
def test_a_one_gram_object_is_given_the_solvers_minimum_mass(floor: float | None) -> None:
    # PyBullet pushes a 1 g cube out of a 30 N top-down pinch; raised to sim.min_object_mass
    # (5 g) the same pinch holds it through the lift. 0 keeps the URDF's mass
    cfg = CellConfig() if floor is None else CellConfig.model_validate({"sim": {"min_object_mass": floor}})
    cell = make_backend(cfg)
    try:
        oracle = SimGroundTruth(cell, cfg)
        cell.gripper = ProbedGripper(cell.gripper, oracle.probe)
        kin = Kinematics(T_world_base=cell.world.T_world_base)
        a = Attempt((cell, oracle, kin), [(_spec("cube_40", mass=0.001), CENTRE)])
        w = cell.world
        felt = p.getDynamicsInfo(a.target.body_id, -1, physicsClientId=w.client)[0]
        expect = 0.001 if floor == 0.0 else cfg.sim.min_object_mass
        assert a.target.mass == pytest.approx(expect) and felt == pytest.approx(expect)
        _approach(a, a.centre()[:2], 0.035)
        a.close()
        cls, ev = a.finish()
        held = oracle.label_held(None)[0]
        if floor == 0.0:
            assert cls == "squeezed_out_in_close" and not held, ev
        else:
            assert held, ev
        # a static body (mass 0) stays static, a heavier one keeps its mass
        static = w.add_object(_spec("cube_40", mass=0.0), (0.3, 0.2, 0.05))
        heavy = w.add_object(_spec("cube_40", mass=0.2), (0.35, 0.25, 0.05))
        assert static.mass == 0.0 and p.getDynamicsInfo(static.body_id, -1, physicsClientId=w.client)[0] == 0.0
        assert heavy.mass == pytest.approx(0.2)
    finally:
        cell.close()
