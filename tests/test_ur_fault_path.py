"""Stops on the (fake) real cell, inside the supervisor's FSM: the real GRASP behaviour runs a grasp
plan through the real ``execute_grasp_plan`` on the ``ur_robotiq`` cell. A protective stop
surfaces as SafetyStopError; the real UNLOCK behaviour waits, releases it through the dashboard
(refused sooner than the controller allows) and the round goes on. An emergency stop ends the round
in FAULT, stops the arm, and nothing more reaches the robot or the gripper. The states that need a
camera are stubs; the guarded approach stops at the controller's contact detection."""

from __future__ import annotations

import numpy as np
import pytest
from fakes.robotiq_server import PHYSICAL_CLOSED, FakeRobotiqServer
from fakes.rtde import FakeController, fake_dashboard_factory, fake_rtde_factory

from behaviours import grasp as grasp_behaviour
from behaviours import unlock as unlock_behaviour
from cell.config import load_config
from cell.execution.run_plan import GRASP_STAGES, ApproachGuard, execute_grasp_plan
from cell.planning.grasp_motion import GraspPlan, Stage
from cell.supervisor.context import Context
from cell.supervisor.records import GraspExecution
from cell.supervisor.runner import Runner
from cell.supervisor.states import Outcome as O
from cell.supervisor.states import State as S
from cell.types import Grasp
from robots.errors import InvalidTrajectoryError, SafetyStopError
from robots.hardware_backend import make_backend
from robots.types import ContactGuard, JointTrajectory, SafetyState

HOME = np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0])


def _move(q0: np.ndarray, dq: np.ndarray, duration: float) -> JointTrajectory:
    t = np.linspace(0, duration, 30)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    return JointTrajectory(t, q0 + s[:, None] * dq, sd[:, None] * dq)


def _plan() -> GraspPlan:
    # 0.4 s each: a cosine move of 0.1 rad peaks at 3.1 rad/s^2, under the arm's 5 (the stream's check)
    pre = _move(HOME, np.array([0.1, 0.05, -0.05, 0, 0, 0]), 0.4)
    approach = _move(pre.positions[-1], np.array([0, 0.08, -0.04, 0, 0, 0]), 0.4)
    lift = _move(approach.positions[-1], np.array([0, -0.08, 0.04, 0, 0, 0]), 0.4)
    return GraspPlan(
        grasp=Grasp(T_world_grasp=np.eye(4), width=0.05),
        stages=[
            Stage("open", "gripper", gripper_command="open"),
            Stage("pre_grasp", "arm", pre),
            Stage("approach", "arm", approach),
            Stage("close", "gripper", gripper_command="close"),
            Stage("lift", "arm", lift),
        ],
        q_grasp=approach.positions[-1],
        T_world_tcp=np.eye(4),
        object_box=None,
    )


def _round(robot: FakeController, plan: GraspPlan, stop_kind: str):  # type: ignore[no-untyped-def]
    with FakeRobotiqServer(activation_time=0.05) as server:
        cfg = load_config(
            None,
            [
                "hardware.camera=none",
                f'hardware.robotiq.host="{server.host}"',
                f"hardware.robotiq.port={server.port}",
                f"hardware.robotiq.closed_count={PHYSICAL_CLOSED}",
                "hardware.ur.unlock_wait_s=0.3",  # the fake controller wants 0.2 s (a UR 5 s)
                "hardware.ur.watchdog_timeout_s=0.5",  # a loaded CI machine; test_ur.py tests the watchdog
            ],
        )
        hw = make_backend(cfg, rtde_factory=fake_rtde_factory(robot), dashboard_factory=fake_dashboard_factory(robot))
        try:
            n_pre = len(hw.arm.prepare(plan.stage("pre_grasp").trajectory))
            guard = None
            if stop_kind == "protective":
                robot.protective_stop_at = n_pre + 20  # 20 targets into the approach
            elif stop_kind == "emergency":
                robot.emergency_stop_at = n_pre + 20
            elif stop_kind == "power_off":
                robot.robot_mode_at = (n_pre + 20, 3)  # POWER_OFF; servoJ still accepted
            elif stop_kind == "frozen":
                robot.data_frozen_at = n_pre + 10  # the RTDE receive side stalls 10 targets into the approach
                guard = ApproachGuard(10.0, 10, 0.5)
            elif stop_kind == "guarded":  # nothing goes wrong: the approach is guarded
                guard = ApproachGuard(10.0, 10, 0.5)
            else:
                assert stop_kind == "force_nan"
                robot.force_nan_at = n_pre + 10  # the force sensor breaks 10 targets into the approach
                guard = ApproachGuard(10.0, 10, 0.5)

            class Stages:
                def execute(self, plan: GraspPlan, ctx: Context) -> GraspExecution:
                    ex = execute_grasp_plan(
                        plan, hw, cfg, stages=GRASP_STAGES, verify=False, raise_errors=True, guard=guard
                    )
                    return GraspExecution(ex.completed, ex.reason, ex.gripper, dict(ex.trajectories))

            seen = {"perceive": 0}

            def stub(ctx: Context) -> object:
                if ctx.state is S.PLAN:
                    ctx.plan = plan
                if ctx.state is S.PERCEIVE:
                    seen["perceive"] += 1
                    return O.OK if seen["perceive"] == 1 else O.AREA_CLEAR
                return O.MISSED if ctx.state is S.VERIFY else O.OK  # then RECOVER (a stub): the round ends

            behaviours = {s: stub for s in S if not s.terminal}
            behaviours[S.GRASP] = grasp_behaviour.run
            behaviours[S.UNLOCK] = unlock_behaviour.run
            ctx = Context(hw=hw, config=cfg, stages=Stages(), rng=np.random.default_rng(0))
            result = Runner(behaviours).run_round(ctx)
            safety = hw.arm.safety_state()
            return result, server.commands(), safety
        finally:
            hw.close()


def test_a_protective_stop_during_the_grasp_is_unlocked_and_the_round_goes_on() -> None:
    robot = FakeController(q=HOME.copy(), unlock_after_s=0.2)
    result, gripper_cmds, safety = _round(robot, _plan(), "protective")
    path = [(t.source, t.outcome, t.target) for t in result.transitions]
    assert ("GRASP", "protective_stop", "UNLOCK") in path
    assert ("UNLOCK", "ok", "RECOVER") in path and result.end_state is S.DONE, path
    assert robot.named("unlockProtectiveStop") and robot.named("reuploadScript")
    assert safety is SafetyState.NORMAL
    # the stream ended at the stop: nothing after it, the gripper never closed
    assert robot.servo_count == robot.protective_stop_at + 1
    assert not any(c.startswith("SET POS 255") for c in gripper_cmds)
    assert len(result.attempts) == 1 and result.attempts[0].verify_success is False


def test_an_unlock_the_safety_mode_reports_packages_later_goes_on() -> None:
    """A UR replies "Protective stop releasing" before its RTDE packages read NORMAL; the safety
    mode was read once, right after the reply: UNLOCK -> FAULT, the run stopped."""
    robot = FakeController(q=HOME.copy(), unlock_after_s=0.2, unlock_lag_s=0.05)
    result, _, safety = _round(robot, _plan(), "protective")
    path = [(t.source, t.outcome, t.target) for t in result.transitions]
    assert ("UNLOCK", "ok", "RECOVER") in path and result.end_state is S.DONE, path
    assert safety is SafetyState.NORMAL


def test_an_unlock_that_never_reads_normal_is_a_fault() -> None:
    robot = FakeController(q=HOME.copy(), unlock_after_s=0.2, unlock_lag_s=3.0)  # past unlock_settle_s (2 s)
    result, _, _ = _round(robot, _plan(), "protective")
    last = result.transitions[-1]
    assert (last.source, last.outcome, last.target) == ("UNLOCK", "fault", "FAULT")
    assert "still stopped 2 s after the unlock" in last.reason and "arm stopped" in last.reason
    assert not robot.named("reuploadScript")  # no control script restarted on a stopped arm


def test_an_unlock_sooner_than_the_controller_allows_is_refused() -> None:
    robot = FakeController(q=HOME.copy(), unlock_after_s=60.0)  # the wait configured is far too short
    result, _, safety = _round(robot, _plan(), "protective")
    last = result.transitions[-1]
    assert (last.source, last.outcome, last.target) == ("UNLOCK", "fault", "FAULT")
    assert "refused" in last.reason and "arm stopped" in last.reason
    assert safety is SafetyState.PROTECTIVE_STOP


def test_an_emergency_stop_during_the_grasp_ends_the_round_in_fault() -> None:
    robot = FakeController(q=HOME.copy())
    result, gripper_cmds, _ = _round(robot, _plan(), "emergency")
    assert result.end_state is S.FAULT
    last = result.transitions[-1]
    assert (last.source, last.outcome, last.target) == ("GRASP", "fault", "FAULT")
    assert "SafetyStopError" in last.reason and "EMERGENCY" in last.reason
    assert "arm stopped" in last.reason  # the runner's safe stop reached the arm (stopJ)
    assert robot.named("stopJ") and not robot.named("unlockProtectiveStop")
    assert robot.servo_count == robot.emergency_stop_at + 1
    assert not any(c.startswith("SET POS 255") for c in gripper_cmds)


def test_a_nan_force_reading_in_the_guarded_approach_is_a_fault_not_a_contact() -> None:
    """Before: NaN tripped the guard as a contact, the arm backed off, RECOVER went home and the next
    attempt began (459 more servo targets): a broken force sensor never became a fault."""
    robot = FakeController(q=HOME.copy())
    result, gripper_cmds, _ = _round(robot, _plan(), "force_nan")
    last = result.transitions[-1]
    assert (last.source, last.outcome, last.target) == ("GRASP", "fault", "FAULT"), result.transitions
    assert "SensorError" in last.reason and "TCP force" in last.reason and "arm stopped" in last.reason
    assert robot.servo_count == robot.force_nan_at + 1  # the stream ended at the first NaN read, no back-off
    assert robot.named("servoStop") and not any(c.startswith("SET POS 255") for c in gripper_cmds)


def test_the_tcp_force_at_rest_is_not_taken_for_contact() -> None:
    """A UR's TCP force reads an offset at rest (a payload set 1 kg off: about 10 N). The guard
    compared the raw reading: 12 N at rest "felt contact" 6 periods into every approach, which
    backed off, attempt after attempt. Below the guard's force the offset is taken off the reading;
    above it the motion is refused before it starts (the payload setting is in doubt)."""
    robot = FakeController(q=HOME.copy(), force_offset=6.0)
    result, gripper_cmds, _ = _round(robot, _plan(), "guarded")
    path = [(t.source, t.outcome, t.target) for t in result.transitions]
    assert ("GRASP", "ok", "VERIFY") in path and result.end_state is S.DONE, path  # the approach ran to its end
    assert any(c.startswith("SET POS 255") for c in gripper_cmds)
    robot = FakeController(q=HOME.copy(), force_offset=12.0)
    result, gripper_cmds, _ = _round(robot, _plan(), "guarded")
    last = result.transitions[-1]
    assert (last.source, last.outcome, last.target) == ("GRASP", "fault", "FAULT"), result.transitions
    assert "12.0 N at rest" in last.reason and "payload" in last.reason
    from robots.settings.hardware import URConfig
    from robots.ur.streaming import resample

    n_pre = len(resample(_plan().stage("pre_grasp").trajectory, URConfig().control_rate_hz))
    assert not robot.named("startContactDetection") and robot.servo_count == n_pre  # the approach never began
    assert not any(c.startswith("SET POS 255") for c in gripper_cmds)


def test_stale_rtde_data_in_the_guarded_approach_is_a_fault() -> None:
    """Frozen receive data reads as no force and perfect tracking: the approach went on blind to
    the end of its plan and the gripper closed. Now the stream stops 26 periods after the stall."""
    robot = FakeController(q=HOME.copy())
    result, gripper_cmds, _ = _round(robot, _plan(), "frozen")
    last = result.transitions[-1]
    assert (last.source, last.outcome, last.target) == ("GRASP", "fault", "FAULT"), result.transitions
    assert "SensorError" in last.reason and "no new RTDE data" in last.reason and "arm stopped" in last.reason
    assert robot.data_frozen_at is not None and robot.servo_count == robot.data_frozen_at + 1 + 26
    assert not any(c.startswith("SET POS 255") for c in gripper_cmds)


def test_the_robot_powered_off_during_a_motion_is_a_fault_at_once() -> None:
    """Before: the robot mode was read before a trajectory only: 118 more servo targets went out
    after the controller said POWER_OFF, and the fault came at the next stage."""
    robot = FakeController(q=HOME.copy())
    result, _, _ = _round(robot, _plan(), "power_off")
    last = result.transitions[-1]
    assert (last.source, last.outcome, last.target) == ("GRASP", "fault", "FAULT"), result.transitions
    assert "POWER_OFF during the trajectory" in last.reason, last.reason
    assert robot.servo_count == robot.robot_mode_at[0] + 1  # type: ignore[index]


def test_the_guarded_approach_stops_at_the_controllers_contact_detection() -> None:
    robot = FakeController(q=HOME.copy())
    plan = _plan()
    with FakeRobotiqServer(activation_time=0.05) as server:
        cfg = load_config(
            None,
            [
                "hardware.camera=none",
                f'hardware.robotiq.host="{server.host}"',
                f"hardware.robotiq.port={server.port}",
                f"hardware.robotiq.closed_count={PHYSICAL_CLOSED}",
                "hardware.ur.watchdog_timeout_s=0.5",
            ],
        )
        hw = make_backend(cfg, rtde_factory=fake_rtde_factory(robot), dashboard_factory=fake_dashboard_factory(robot))
        try:
            n_pre = len(hw.arm.prepare(plan.stage("pre_grasp").trajectory))
            robot.contact_at = n_pre + 15  # 15 targets into the approach the controller feels contact
            guard = ApproachGuard(10.0, 10, 0.5)  # no target points here: the jaws straddle nothing
            ex = execute_grasp_plan(plan, hw, cfg, stages=GRASP_STAGES, verify=False, guard=guard)
            assert ex.backed_off and ex.contact is not None, ex.reason
            assert ex.contact.force == pytest.approx(25.0) and ex.contact.sample <= 16
            assert [c.name for c in robot.commands if "ContactDetection" in c.name] == [
                "startContactDetection",
                "stopContactDetection",
            ]
            assert len(robot.named("startContactDetection")[0].args[0]) == 6
            assert "close" not in ex.results and hw.arm.safety_state() is SafetyState.NORMAL
            start = plan.stage("approach").trajectory.positions[0]
            assert np.abs(hw.arm.joint_positions() - start).max() < 1e-2  # backed off to the approach start
            robot.safety_mode = 7
            with pytest.raises(SafetyStopError, match="EMERGENCY_STOP; only a person") as err:
                hw.arm.unlock_protective_stop()  # a person must release an e-stop
            assert err.value.kind == "emergency"
            robot.safety_mode = 1
            with pytest.raises(Exception, match="guard force"):
                hw.arm.execute_guarded(plan.stage("approach").trajectory, ContactGuard(float("nan")))
            n_sent = len(robot.commands)
            for bad in (ContactGuard(10.0, (float("nan"),) * 3), ContactGuard(10.0, (0.0, 0.0, 0.0))):
                # the controller's contact detection given NaN is off without a word: refused first
                with pytest.raises(InvalidTrajectoryError, match="guard direction"):
                    hw.arm.execute_guarded(plan.stage("approach").trajectory, bad)
            with pytest.raises(InvalidTrajectoryError, match="guard max_force"):
                hw.arm.execute_guarded(plan.stage("approach").trajectory, ContactGuard(10.0, (0, 0, -1), float("inf")))
            assert not [c.name for c in robot.commands[n_sent:] if c.name in ("startContactDetection", "servoJ")]
        finally:
            hw.close()


def test_a_stage_that_no_longer_starts_where_the_arm_is_is_not_sent() -> None:
    """Issue #16, finding 5: after something pushed the arm far off the plan, the next stage would
    start too far away and the arm would refuse it (an InvalidTrajectoryError fault). It is not sent:
    the grasp stops there with the reason, and the arm has refused nothing."""
    robot = FakeController(q=HOME.copy())
    plan = _plan()
    with FakeRobotiqServer(activation_time=0.05) as server:
        cfg = load_config(
            None,
            [
                "hardware.camera=none",
                f'hardware.robotiq.host="{server.host}"',
                f"hardware.robotiq.port={server.port}",
                f"hardware.robotiq.closed_count={PHYSICAL_CLOSED}",
                "hardware.ur.watchdog_timeout_s=0.5",
            ],
        )
        hw = make_backend(cfg, rtde_factory=fake_rtde_factory(robot), dashboard_factory=fake_dashboard_factory(robot))
        try:
            ex = execute_grasp_plan(plan, hw, cfg, stages=("pre_grasp",), verify=False)
            assert ex.completed
            robot.q = robot.q + np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0])  # pushed far off the plan
            n = len(robot.named("servoJ"))
            ex = execute_grasp_plan(plan, hw, cfg, stages=("approach",), verify=False)
            assert not ex.completed and ex.error is None and ex.failed_stage == "approach"
            assert "off where the stage starts" in ex.reason
            assert len(robot.named("servoJ")) == n  # nothing was sent
        finally:
            hw.close()
