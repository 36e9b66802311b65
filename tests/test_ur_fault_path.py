"""A protective stop on the (fake) real cell, inside the supervisor's FSM: the real GRASP
behaviour runs a grasp plan through the real ``execute_grasp_plan`` on the ``ur_robotiq`` cell;
the stop surfaces as SafetyStopError, the runner goes to FAULT, stops the arm, and nothing more
reaches the robot or the gripper. The states before GRASP are stubs (no camera here)."""

from __future__ import annotations

import numpy as np
from fakes.robotiq_server import PHYSICAL_CLOSED, FakeRobotiqServer
from fakes.rtde import FakeController, fake_rtde_factory

from cell.config import load_config
from cell.types import Grasp
from robots.hardware_backend import make_backend
from robots.types import JointTrajectory

HOME = np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0])


def _move(q0: np.ndarray, dq: np.ndarray, duration: float) -> JointTrajectory:
    t = np.linspace(0, duration, 30)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    return JointTrajectory(t, q0 + s[:, None] * dq, sd[:, None] * dq)


def test_protective_stop_during_grasp_ends_the_round_in_fault() -> None:
    from behaviours import grasp as grasp_behaviour
    from cell.execution.run_plan import GRASP_STAGES, execute_grasp_plan
    from cell.planning.grasp_motion import GraspPlan, Stage
    from cell.supervisor.context import Context
    from cell.supervisor.records import GraspExecution
    from cell.supervisor.runner import Runner
    from cell.supervisor.states import Outcome as O
    from cell.supervisor.states import State as S

    robot = FakeController(q=HOME.copy())
    with FakeRobotiqServer(activation_time=0.05) as server:
        cfg = load_config(
            None,
            [
                "hardware.camera=none",
                f'hardware.robotiq.host="{server.host}"',
                f"hardware.robotiq.port={server.port}",
                f"hardware.robotiq.closed_count={PHYSICAL_CLOSED}",
            ],
        )
        hw = make_backend(cfg, rtde_factory=fake_rtde_factory(robot))
        try:
            pre = _move(HOME, np.array([0.1, 0.05, -0.05, 0, 0, 0]), 0.2)
            approach = _move(pre.positions[-1], np.array([0, 0.08, -0.04, 0, 0, 0]), 0.2)
            lift = _move(approach.positions[-1], np.array([0, -0.08, 0.04, 0, 0, 0]), 0.2)
            plan = GraspPlan(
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
            n_pre = len(hw.arm.prepare(pre))
            robot.protective_stop_at = n_pre + 20  # 20 targets into the approach

            class Stages:
                def execute(self, plan: GraspPlan, ctx: Context) -> GraspExecution:
                    ex = execute_grasp_plan(plan, hw, cfg, stages=GRASP_STAGES, verify=False, raise_errors=True)
                    return GraspExecution(ex.completed, ex.reason, ex.gripper, dict(ex.trajectories))

            def stub(outcome: object):  # type: ignore[no-untyped-def]
                def run(ctx: Context) -> object:
                    if ctx.state is S.PLAN:
                        ctx.plan = plan
                    return outcome

                return run

            behaviours = {s: stub(O.OK) for s in S if not s.terminal}
            behaviours[S.GRASP] = grasp_behaviour.run
            ctx = Context(hw=hw, config=cfg, stages=Stages(), rng=np.random.default_rng(0))
            result = Runner(behaviours).run_round(ctx)
            gripper_cmds_at_end = server.commands()
        finally:
            hw.close()

    assert result.end_state is S.FAULT
    last = result.transitions[-1]
    assert (last.source, last.outcome, last.target) == ("GRASP", "fault", "FAULT")
    assert "SafetyStopError" in last.reason and "PROTECTIVE_STOP" in last.reason
    assert "arm stopped" in last.reason  # the runner's safe stop reached the arm (stopJ)
    assert robot.named("stopJ")
    # the stream ended at the stop: nothing after it, the gripper never closed, no lift
    assert robot.servo_count == robot.protective_stop_at + 1
    assert not any(c.startswith("SET POS 255") for c in gripper_cmds_at_end)
    assert len(result.attempts) == 1 and result.attempts[0].verify_success is False
