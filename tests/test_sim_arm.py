"""Simulated arm: tracking, validation before motion, protective stops on unexpected contact."""

from __future__ import annotations

import numpy as np
import pytest

from cell.planning.kinematics import Kinematics
from robots.errors import InvalidTrajectoryError, SafetyStopError
from robots.sim.backend import SimCell
from robots.sim.objects import find_object, list_objects
from robots.sim.scripted import joint_move, top_down_pose
from robots.types import ContactGuard, JointTrajectory, SafetyState


@pytest.fixture()
def home(cell: SimCell) -> SimCell:
    cell.world.clear_objects()
    cell.arm.clear_allowed_contacts()
    cell.arm.reset_safety()
    cell.arm.move_to(np.asarray(cell.world.config.robot.home))
    cell.gripper.open()
    return cell


def _ik(kin: Kinematics, T: np.ndarray, seed: np.ndarray) -> np.ndarray:
    sols = kin.ik(T, seed)
    assert sols, f"no IK for {T[:3, 3]}"
    return np.asarray(sols[0])


def test_execute_tracks_and_reaches(home: SimCell, kin: Kinematics) -> None:
    arm = home.arm
    q0 = arm.joint_positions()
    q1 = _ik(kin, top_down_pose([0.5, 0.05, 0.25], 0.3), q0)
    traj = joint_move(q0, q1, arm.specs)
    t0 = home.clock.now()
    res = arm.execute(traj)
    assert res.completed and res.stop_reason is None
    assert res.max_tracking_error < 0.02
    assert res.duration >= traj.duration - 1e-9
    assert home.clock.now() - t0 == pytest.approx(res.duration)
    np.testing.assert_allclose(arm.joint_positions(), q1, atol=2e-3)
    np.testing.assert_allclose(arm.tcp_pose()[:3, 3], [0.5, 0.05, 0.25], atol=3e-3)


def test_invalid_trajectory_refused_before_motion(home: SimCell) -> None:
    arm = home.arm
    q0 = arm.joint_positions()
    far = q0 + np.array([1.0, 0, 0, 0, 0, 0])
    fast = JointTrajectory(
        times=np.array([0.0, 0.1]), positions=np.stack([q0, far]), velocities=np.stack([np.zeros(6), np.full(6, 10.0)])
    )
    t0 = home.clock.now()
    with pytest.raises(InvalidTrajectoryError, match="velocity"):
        arm.execute(fast)
    with pytest.raises(InvalidTrajectoryError, match="starts"):
        arm.execute(joint_move(far, q0, arm.specs))
    with pytest.raises(InvalidTrajectoryError, match="joint names"):
        t = joint_move(q0, q0 + 0.1, arm.specs)
        t.joint_names = ("a", "b", "c", "d", "e", "f")
        arm.execute(t)
    assert home.clock.now() == t0  # no physics ran
    np.testing.assert_array_equal(arm.joint_positions(), q0)


def test_protective_stop_on_table_contact(home: SimCell, kin: Kinematics) -> None:
    arm = home.arm
    q_above = _ik(kin, top_down_pose([0.5, 0.0, 0.10]), arm.joint_positions())
    arm.execute(joint_move(arm.joint_positions(), q_above, arm.specs))
    q_into = _ik(kin, top_down_pose([0.5, 0.0, -0.03]), q_above)  # fingertips 4 cm into the table
    with pytest.raises(SafetyStopError, match="table"):
        arm.execute(joint_move(q_above, q_into, arm.specs, min_duration=1.0))
    assert arm.safety_state() is SafetyState.PROTECTIVE_STOP
    assert arm.tcp_pose()[2, 3] > -0.01  # stopped on contact, not pushed through
    with pytest.raises(SafetyStopError, match="reset_safety"):
        arm.execute(joint_move(arm.joint_positions(), q_above, arm.specs))
    arm.reset_safety()
    arm.execute(joint_move(arm.joint_positions(), q_above, arm.specs))
    assert arm.safety_state() is SafetyState.NORMAL


def test_pressing_on_object_stops_unless_allowed(home: SimCell, kin: Kinematics) -> None:
    arm, w = home.arm, home.world
    cube = w.add_object(find_object(list_objects("primitives"), "cube_50"), (0.5, 0.0, 0.025))
    w.step(60)
    home.gripper.close()  # a closed hand pushes down on the cube's top
    q_above = _ik(kin, top_down_pose([0.5, 0.0, 0.15]), arm.joint_positions())
    arm.execute(joint_move(arm.joint_positions(), q_above, arm.specs))
    q_press = _ik(kin, top_down_pose([0.5, 0.0, 0.03]), q_above)
    with pytest.raises(SafetyStopError, match="cube_50"):
        arm.execute(joint_move(q_above, q_press, arm.specs, min_duration=1.0))
    arm.reset_safety()
    arm.execute(joint_move(arm.joint_positions(), q_above, arm.specs))
    arm.allow_contact([cube.body_id])
    assert cube.body_id in arm.allowed_contacts
    q_touch = _ik(kin, top_down_pose([0.5, 0.0, 0.06]), q_above)
    res = arm.execute(joint_move(q_above, q_touch, arm.specs))
    assert res.completed  # allowed: no protective stop ...
    force, link, vec = arm.felt_contact()
    assert force > 30.0 and link  # ... though the wrist feels it pressing (a force sensor would)
    assert vec[2] > 0.8 * np.linalg.norm(vec) > 0  # the cube pushes the hand up: against a descent
    arm.execute(joint_move(arm.joint_positions(), q_above, arm.specs))
    arm.clear_allowed_contacts()
    assert not arm.allowed_contacts
    # the same press, guarded: it stops at the first contact instead, short of the goal
    arm.allow_contact([cube.body_id])
    guarded = arm.execute_guarded(joint_move(q_above, q_touch, arm.specs), ContactGuard(10.0))
    assert not guarded.completed and guarded.contact is not None and guarded.contact.force > 10.0
    assert guarded.contact.fraction < 1.0 and arm.safety_state() is SafetyState.NORMAL
    arm.execute(joint_move(arm.joint_positions(), q_above, arm.specs))
    # guarded in the motion's direction with a high limit across it: landing on the top is a
    # force against the motion, which still stops it
    down = ContactGuard(10.0, (0.0, 0.0, -1.0), max_force=200.0)
    landed = arm.execute_guarded(joint_move(q_above, q_touch, arm.specs), down)
    assert landed.contact is not None and "against the motion" in landed.contact.where
    arm.clear_allowed_contacts()


def test_an_object_only_the_gripper_carries_does_not_stop_the_arm(home: SimCell, kin: Kinematics) -> None:
    # a cube pinched and lifted, then contacts no longer allowed (as after a release that left an
    # object hanging on a finger): the pinch is internal, a real arm feels only the weight. Set down
    # on the table and pressed there, the same cube stops the arm again.
    arm, w = home.arm, home.world
    cube = w.add_object(find_object(list_objects("primitives"), "cube_40"), (0.5, 0.0, 0.02))
    w.step(60)
    q_above = _ik(kin, top_down_pose([0.5, 0.0, 0.15]), arm.joint_positions())
    arm.execute(joint_move(arm.joint_positions(), q_above, arm.specs))
    arm.allow_contact([cube.body_id])
    q_grip = _ik(kin, top_down_pose([0.5, 0.0, 0.035]), q_above)
    arm.execute(joint_move(q_above, q_grip, arm.specs, min_duration=1.0))
    home.gripper.close(force=120.0)  # pinched hard: well over the 30 N contact limit
    arm.execute(joint_move(q_grip, q_above, arm.specs, min_duration=1.0))
    arm.clear_allowed_contacts()
    assert w.object_pose(cube.body_id)[2, 3] > 0.1  # held up in the air
    q_side = _ik(kin, top_down_pose([0.45, 0.1, 0.15]), q_above)
    assert arm.execute(joint_move(q_above, q_side, arm.specs, min_duration=1.0)).completed
    q_down = _ik(kin, top_down_pose([0.45, 0.1, 0.0]), q_side)  # pushes the held cube into the table
    with pytest.raises(SafetyStopError, match="cube_40"):
        arm.execute(joint_move(q_side, q_down, arm.specs, min_duration=1.0))
