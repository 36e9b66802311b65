"""The shadow backend: the PyBullet cell behind the real drivers' pre-motion checks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cell.config import load_config
from robots.errors import InvalidTrajectoryError
from robots.shadow_backend import make_backend
from robots.types import JointTrajectory
from robots.ur.kinematics import tcp_poses


def _move(q0: np.ndarray, dq: np.ndarray, duration: float) -> JointTrajectory:
    t = np.linspace(0, duration, 40)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    return JointTrajectory(t, q0 + s[:, None] * dq, sd[:, None] * dq)


def test_shadow_checks_logs_and_runs_in_the_simulator(tmp_path: Path) -> None:
    log_file = tmp_path / "shadow.jsonl"
    cfg = load_config(
        None,
        [
            "hardware.shadow_print=false",
            f'hardware.shadow_log="{log_file}"',
            "hardware.ur.workspace_min=[-0.85, -0.85, 0.2]",
        ],
    )
    cell = make_backend(cfg)
    try:
        assert cell.backend_name == "ur_robotiq_shadow"
        q0 = cell.arm.joint_positions()
        ok = _move(q0, np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.2]), 1.0)
        res = cell.arm.execute(ok)
        assert res.completed
        np.testing.assert_allclose(cell.arm.joint_positions(), ok.positions[-1], atol=0.02)  # the sim moved

        # the shoulder lowers the TCP below the box floor: refused before the simulator moves
        q1 = cell.arm.joint_positions()
        down = q1 + np.array([0.0, 0.6, 0.0, 0.0, 0.0, 0.0])
        assert tcp_poses(down, cfg.hardware.ur.model, cfg.hardware.ur.tcp_offset)[2, 3] < 0.2
        with pytest.raises(InvalidTrajectoryError, match="workspace box"):
            cell.arm.execute(_move(q1, down - q1, 1.5))
        np.testing.assert_allclose(cell.arm.joint_positions(), q1, atol=1e-3)

        grip = cell.gripper.close()
        assert grip.width < 0.01
        recs = cell.shadow_log.records  # type: ignore[attr-defined]
    finally:
        cell.close()
    stream = recs[0]
    assert stream["command"] == "servoJ stream" and stream["targets"] == 501 and stream["rate_hz"] == 500.0
    assert stream["peak_speed_frac"] <= 1.0
    assert recs[1]["command"] == "servoStop"
    # the refused trajectory sent nothing; the close is the registers the Robotiq driver would set:
    # speed 20-150 mm/s and force 20-235 N over 0-255 (e.g. 0.1 m/s -> SPE 157, 60 N -> FOR 47)
    spe = round(255 * (cfg.gripper.close_speed - 0.02) / 0.13)
    force = round(255 * (cfg.gripper.close_force - 20.0) / 215.0)
    assert recs[2] == {"device": "robotiq", "command": f"SET POS 255 SPE {spe} FOR {force} GTO 1"}
    assert len(recs) == 3
    assert [json.loads(line) for line in log_file.read_text().splitlines()] == recs


def test_the_dry_run_refuses_at_plan_time_what_the_real_arm_would() -> None:
    """The shadow arm checked the workspace box in execute only: PLAN (``check_motion``) passed a
    grasp leaving it, and the dry run faulted mid-attempt where the real arm's plan is passed over.
    An empty trajectory is refused by name, not an IndexError."""
    from robots.hal import Arm
    from robots.ur.arm import URArm

    cfg = load_config(None, ["hardware.shadow_print=false", "hardware.ur.workspace_min=[-0.85, -0.85, 0.80]"])
    cell = make_backend(cfg)
    try:
        traj = _move(cell.arm.joint_positions(), np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0]), 1.0)
        with pytest.raises(InvalidTrajectoryError, match="leaves the workspace box"):
            cell.arm.check_motion(traj)
    finally:
        cell.close()
    empty = JointTrajectory(np.zeros(0), np.zeros((0, 6)), np.zeros((0, 6)))
    arm = URArm(cfg.hardware.ur, cfg.robot, connect=False)
    for check in (arm.check_motion, lambda t: Arm.check_motion(arm, t)):
        with pytest.raises(InvalidTrajectoryError, match="at least 2 samples"):
            check(empty)
