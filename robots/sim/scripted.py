"""Scripted motions for driving the simulated cell by hand (tests, demos, benchmarks).

Not the planner: no collision checking. ``joint_move`` is a quintic (minimum-jerk) joint-space
move timed to stay inside the arm's velocity and acceleration limits; ``top_down_pick`` goes
above a point, descends, closes, and lifts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.types import ArmSpecs, ExecutionResult, FloatArray, GripperResult, JointTrajectory

SAMPLE_RATE_HZ = 125.0  # the rate a real UR controller takes samples at (RTDE servoj)
LIMIT_MARGIN = 0.9


def joint_move(q0: FloatArray, q1: FloatArray, specs: ArmSpecs, *, min_duration: float = 0.2) -> JointTrajectory:
    """Quintic rest-to-rest move from q0 to q1 sampled at SAMPLE_RATE_HZ."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    dq = q1 - q0
    d = np.abs(dq)
    # quintic peak velocity 1.875 d/T and peak acceleration 5.7735 d/T^2
    t_v = np.max(1.875 * d / (specs.velocity_limits * LIMIT_MARGIN))
    t_a = np.max(np.sqrt(5.7735 * d / (specs.acceleration_limits * LIMIT_MARGIN)))
    T = max(min_duration, float(t_v), float(t_a))
    n = max(2, int(np.ceil(T * SAMPLE_RATE_HZ)) + 1)
    t = np.linspace(0.0, T, n)
    s = t / T
    pos = 10 * s**3 - 15 * s**4 + 6 * s**5
    vel = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
    acc = (60 * s - 180 * s**2 + 120 * s**3) / T**2
    return JointTrajectory(
        times=t,
        positions=q0 + pos[:, None] * dq,
        velocities=vel[:, None] * dq,
        accelerations=acc[:, None] * dq,
        joint_names=specs.joint_names,
    )


def top_down_pose(position: FloatArray, yaw: float = 0.0) -> FloatArray:
    """TCP pose with the approach (x) pointing down and the closing axis (y) at ``yaw`` about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, 0] = (0.0, 0.0, -1.0)
    T[:3, 1] = (c, s, 0.0)
    T[:3, 2] = np.cross(T[:3, 0], T[:3, 1])
    T[:3, 3] = position
    return T


@dataclass
class PickOutcome:
    close: GripperResult
    after_lift: GripperResult
    moves: list[ExecutionResult]


def top_down_pick(
    cell,
    kinematics,
    T_world_tcp: FloatArray,
    *,
    approach: float = 0.10,
    lift: float = 0.10,
    object_ids: tuple[int, ...] = (),
) -> PickOutcome:  # type: ignore[no-untyped-def]
    """Pre-grasp ``approach`` above, descend, close, lift ``lift``: each move by IK + joint_move."""
    arm, gripper = cell.arm, cell.gripper

    def ik(T: FloatArray, seed: FloatArray) -> FloatArray:
        sols = kinematics.ik(T, seed)
        if not sols:
            raise RuntimeError(f"no IK solution for TCP at {np.round(T[:3, 3], 3).tolist()}")
        return np.asarray(sols[0], float)

    up = np.eye(4)
    pre = T_world_tcp.copy()
    pre[:3, 3] += (0, 0, approach)
    up = T_world_tcp.copy()
    up[:3, 3] += (0, 0, lift)
    q = arm.joint_positions()
    moves = []
    gripper.open()
    q_pre = ik(pre, q)
    moves.append(arm.execute(joint_move(q, q_pre, arm.specs)))
    q_grasp = ik(T_world_tcp, q_pre)
    arm.allow_contact(object_ids)
    moves.append(arm.execute(joint_move(arm.joint_positions(), q_grasp, arm.specs, min_duration=1.0)))
    closed = gripper.close()
    q_up = ik(up, q_grasp)
    moves.append(arm.execute(joint_move(arm.joint_positions(), q_up, arm.specs, min_duration=1.0)))
    cell.clock.sleep(0.5)
    return PickOutcome(close=closed, after_lift=GripperResult(gripper.width(), closed.object_detected), moves=moves)
