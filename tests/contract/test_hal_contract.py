"""Generic HAL contract checks (see conftest.py for how a backend is chosen)."""

from __future__ import annotations

import numpy as np
import pytest

from robots.errors import InvalidTrajectoryError
from robots.hal import Arm, CellHardware, Clock, DepthCamera, Gripper
from robots.types import CameraFrame, ExecutionResult, GripperResult, JointTrajectory, SafetyState


def _rigid(T: np.ndarray) -> bool:
    return (
        T.shape == (4, 4)
        and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)
        and np.allclose(T[3], [0, 0, 0, 1])
        and np.linalg.det(T[:3, :3]) > 0
    )


def _small_move(arm: Arm, delta: float, duration: float = 1.0) -> JointTrajectory:
    """Rest-to-rest cosine move of the last joint by ``delta`` rad, at the arm's control rate."""
    q0 = arm.joint_positions()
    n = max(2, int(duration * arm.specs.control_rate_hz) + 1)
    t = np.linspace(0.0, duration, n)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    sdd = 0.5 * (np.pi / duration) ** 2 * np.cos(np.pi * t / duration)
    d = np.zeros(arm.specs.dof)
    d[-1] = delta
    return JointTrajectory(t, q0 + s[:, None] * d, sd[:, None] * d, sdd[:, None] * d, arm.specs.joint_names)


def test_devices_implement_the_interfaces(hw: CellHardware) -> None:
    assert isinstance(hw.arm, Arm) and isinstance(hw.gripper, Gripper)
    assert isinstance(hw.camera, DepthCamera) and isinstance(hw.clock, Clock)
    assert all(isinstance(c, DepthCamera) for c in hw.extra_cameras.values())
    assert hw.backend_name


def test_arm_specs_are_consistent(hw: CellHardware) -> None:
    s = hw.arm.specs
    assert s.dof == len(s.joint_names) == 6
    for arr in (s.lower_limits, s.upper_limits, s.velocity_limits, s.acceleration_limits):
        assert np.asarray(arr).shape == (s.dof,) and np.all(np.isfinite(arr))
    assert np.all(s.lower_limits < s.upper_limits)
    assert np.all(s.velocity_limits > 0) and np.all(s.acceleration_limits > 0)
    assert s.control_rate_hz > 0 and s.max_tracking_error > 0


def test_arm_state(hw: CellHardware) -> None:
    q, qd = hw.arm.joint_positions(), hw.arm.joint_velocities()
    assert q.shape == qd.shape == (6,) and np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
    s = hw.arm.specs
    assert np.all(q >= s.lower_limits - 1e-6) and np.all(q <= s.upper_limits + 1e-6)
    assert _rigid(hw.arm.tcp_pose())
    assert hw.arm.safety_state() is SafetyState.NORMAL


def test_execute_small_move_and_back(hw: CellHardware) -> None:
    arm = hw.arm
    q0 = arm.joint_positions()
    t0 = hw.clock.now()
    res = arm.execute(_small_move(arm, 0.1))
    assert isinstance(res, ExecutionResult) and res.completed
    assert 0 <= res.max_tracking_error < arm.specs.max_tracking_error
    assert res.final_positions.shape == (6,)
    np.testing.assert_allclose(arm.joint_positions()[-1], q0[-1] + 0.1, atol=5e-3)
    assert hw.clock.now() - t0 >= 1.0 - 1e-6
    assert arm.execute(_small_move(arm, -0.1)).completed
    np.testing.assert_allclose(arm.joint_positions(), q0, atol=5e-3)


def test_invalid_trajectories_refused_without_motion(hw: CellHardware) -> None:
    arm = hw.arm
    q0 = arm.joint_positions()
    good = _small_move(arm, 0.1)
    bad_shape = JointTrajectory(good.times, good.positions[:, :5], good.velocities[:, :5])
    too_fast = _small_move(arm, 3.0, duration=0.2)
    far_start = JointTrajectory(good.times, good.positions + 0.5, good.velocities)
    nan = JointTrajectory(good.times, np.where(good.positions > -1e9, np.nan, 0.0), good.velocities)
    for traj in (bad_shape, too_fast, far_start, nan):
        with pytest.raises(InvalidTrajectoryError):
            arm.execute(traj)
    np.testing.assert_allclose(arm.joint_positions(), q0, atol=1e-4)
    assert arm.safety_state() is SafetyState.NORMAL


def test_stop_holds(hw: CellHardware) -> None:
    hw.arm.stop()
    q = hw.arm.joint_positions()
    hw.clock.sleep(0.2)
    np.testing.assert_allclose(hw.arm.joint_positions(), q, atol=2e-3)


def test_gripper_open_close_empty(hw: CellHardware) -> None:
    g = hw.gripper
    s = g.specs
    assert 0 <= s.min_width < s.max_width and s.max_force > 0 and s.max_speed > 0
    r = g.open()
    assert isinstance(r, GripperResult) and r.width == pytest.approx(s.max_width, abs=0.003)
    r = g.close(speed=s.max_speed / 2, force=min(60.0, s.max_force))
    assert not r.object_detected and r.width < s.min_width + 0.006
    assert g.width() == pytest.approx(r.width, abs=1e-3)
    r = g.open()
    assert r.width > s.max_width - 0.003


def test_camera_frame(hw: CellHardware) -> None:
    for cam in [hw.camera, *hw.extra_cameras.values()]:
        frame = cam.capture()
        K = cam.specs.intrinsics
        assert isinstance(frame, CameraFrame) and frame.intrinsics == K
        assert frame.rgb.shape == (K.height, K.width, 3) and frame.rgb.dtype == np.uint8
        assert frame.depth.shape == (K.height, K.width) and frame.depth.dtype == np.float32
        valid = frame.depth[np.isfinite(frame.depth) & (frame.depth > 0)]
        assert valid.size > 0.5 * frame.depth.size
        assert valid.min() >= cam.specs.min_depth - 1e-6 and valid.max() <= cam.specs.max_depth + 1e-6
        assert _rigid(frame.T_world_camera)
        assert frame.timestamp <= hw.clock.now() + 1e-9


def test_clock_monotonic_and_sleeps(hw: CellHardware) -> None:
    a = hw.clock.now()
    hw.clock.sleep(0.05)
    b = hw.clock.now()
    assert b - a >= 0.05 - 1e-9
