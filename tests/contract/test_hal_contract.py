"""Generic HAL contract checks (see conftest.py for how a backend is chosen). The checks that
need a fault (a protective stop, a tracking error, an object between the jaws) get it from the
backend's ``rig`` (tests/fakes/rigs.py) and are skipped where there is none."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from fakes.rigs import FaultRig

from robots.errors import InvalidTrajectoryError, SafetyStopError, TrackingError
from robots.hal import Arm, CellHardware, Clock, DepthCamera, Gripper, frame_stamp_problem
from robots.types import CameraFrame, ExecutionResult, GripperResult, JointTrajectory, SafetyState


def _rigid(T: np.ndarray) -> bool:
    return (
        T.shape == (4, 4)
        and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)
        and np.allclose(T[3], [0, 0, 0, 1])
        and np.linalg.det(T[:3, :3]) > 0
    )


MARGIN = 1.2  # the test moves stay this far below the arm's velocity and acceleration limits


def _duration(arm: Arm, d: np.ndarray, nominal: float) -> float:
    """The time for a rest-to-rest cosine move by ``d`` rad: ``nominal``, or longer where the arm's
    limits need it (a cell set to its first-run speeds, e.g. hardware.ur.speed_scaling = 0.1). A cosine
    move of |d| in T s peaks at pi/2 |d|/T rad/s and pi^2/2 |d|/T^2 rad/s^2."""
    d = np.abs(np.asarray(d, dtype=float))
    v = float(np.max(d / np.asarray(arm.specs.velocity_limits, dtype=float)))
    a = float(np.max(d / np.asarray(arm.specs.acceleration_limits, dtype=float)))
    return max(nominal, MARGIN * np.pi / 2 * v, float(np.sqrt(MARGIN * np.pi**2 / 2 * a)))


def _cosine(arm: Arm, d: np.ndarray, duration: float) -> JointTrajectory:
    """Rest-to-rest cosine move by ``d`` rad (per joint) in ``duration`` s, at the arm's control rate."""
    q0 = arm.joint_positions()
    n = max(2, int(duration * arm.specs.control_rate_hz) + 1)
    t = np.linspace(0.0, duration, n)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    sdd = 0.5 * (np.pi / duration) ** 2 * np.cos(np.pi * t / duration)
    return JointTrajectory(t, q0 + s[:, None] * d, sd[:, None] * d, sdd[:, None] * d, arm.specs.joint_names)


def _move_by(arm: Arm, d: np.ndarray, nominal: float = 1.0) -> JointTrajectory:
    """A cosine move by ``d`` rad within the arm's limits: ``nominal`` s or as long as they need."""
    return _cosine(arm, d, _duration(arm, d, nominal))


def _last_joint(arm: Arm, delta: float) -> np.ndarray:
    d = np.zeros(arm.specs.dof)
    d[-1] = delta
    return d


def _small_move(arm: Arm, delta: float, nominal: float = 1.0) -> JointTrajectory:
    """A move of the last joint by ``delta`` rad within the arm's limits (``nominal`` s at least)."""
    return _move_by(arm, _last_joint(arm, delta), nominal)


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
    move = _small_move(arm, 0.1)
    res = arm.execute(move)
    assert isinstance(res, ExecutionResult) and res.completed
    assert 0 <= res.max_tracking_error < arm.specs.max_tracking_error
    assert res.final_positions.shape == (6,)
    np.testing.assert_allclose(arm.joint_positions()[-1], q0[-1] + 0.1, atol=5e-3)
    assert hw.clock.now() - t0 >= move.times[-1] - 1e-6
    assert arm.execute(_small_move(arm, -0.1)).completed
    np.testing.assert_allclose(arm.joint_positions(), q0, atol=5e-3)


def test_invalid_trajectories_refused_without_motion(hw: CellHardware) -> None:
    arm = hw.arm
    q0 = arm.joint_positions()
    good = _small_move(arm, 0.1)
    bad_shape = JointTrajectory(good.times, good.positions[:, :5], good.velocities[:, :5])
    too_fast = _cosine(arm, _last_joint(arm, 3.0), 0.2)  # 24 rad/s: over any arm's limit
    far_start = JointTrajectory(good.times, good.positions + 0.5, good.velocities)
    nan = JointTrajectory(good.times, np.where(good.positions > -1e9, np.nan, 0.0), good.velocities)
    for traj in (bad_shape, too_fast, far_start, nan):
        with pytest.raises(InvalidTrajectoryError):
            arm.execute(traj)
    np.testing.assert_allclose(arm.joint_positions(), q0, atol=1e-4)
    assert arm.safety_state() is SafetyState.NORMAL


def _back_to(arm: Arm, q0: np.ndarray) -> None:
    """Return to ``q0`` in joint space (a stop or a collision may have pushed any joint)."""
    d = np.asarray(q0, dtype=float) - arm.joint_positions()
    if np.max(np.abs(d)) > 1e-4:
        assert arm.execute(_move_by(arm, d, nominal=max(0.5, 4.0 * float(np.max(np.abs(d)))))).completed


def test_stop_ends_a_moving_arm(hw: CellHardware) -> None:
    """stop() from another thread ends a running execute (completed=False) and the arm holds."""
    arm, clock = hw.arm, hw.clock
    q0 = arm.joint_positions()
    outcome: dict[str, object] = {}
    traj = _small_move(arm, 0.3, nominal=3.0)

    def move() -> None:
        try:
            outcome["result"] = arm.execute(traj)
        except Exception as exc:  # reported below, in the test's thread
            outcome["error"] = exc

    t0 = clock.now()
    mover = threading.Thread(target=move, name="contract-move", daemon=True)
    mover.start()
    deadline = time.monotonic() + 120.0 + 3.0 * float(traj.times[-1])  # wall time, for a slow cell
    while clock.now() - t0 < traj.times[-1] / 3 and mover.is_alive() and time.monotonic() < deadline:
        time.sleep(0.002)  # until the motion is a third done, on the backend's clock
    arm.stop()
    mover.join(timeout=120.0 + 3.0 * float(traj.times[-1]))
    assert not mover.is_alive() and "error" not in outcome, outcome.get("error")
    result = outcome["result"]
    assert isinstance(result, ExecutionResult) and not result.completed and result.stop_reason
    moved = float(arm.joint_positions()[-1] - q0[-1])
    assert 0.01 < moved < 0.29, f"stopped after {moved:.3f} rad of 0.3"
    q = arm.joint_positions()
    clock.sleep(0.3)
    np.testing.assert_allclose(arm.joint_positions(), q, atol=2e-3)
    assert arm.safety_state() is SafetyState.NORMAL
    _back_to(arm, q0)


def test_protective_stop_refuses_motion_until_unlocked(hw: CellHardware, rig: FaultRig) -> None:
    arm = hw.arm
    q0 = arm.joint_positions()
    with rig.obstacle(), pytest.raises(SafetyStopError) as err:
        arm.execute(_small_move(arm, 0.1))
    assert err.value.kind == "protective"
    assert arm.safety_state() is SafetyState.PROTECTIVE_STOP
    q = arm.joint_positions()
    with pytest.raises(SafetyStopError):  # no motion while stopped, the obstacle gone or not
        arm.execute(_small_move(arm, 0.05))
    np.testing.assert_allclose(arm.joint_positions(), q, atol=2e-3)
    wait = arm.specs.unlock_wait_s
    if wait is None:
        pytest.skip(f"{hw.backend_name}: the arm cannot unlock a protective stop (a person must)")
    hw.clock.sleep(wait)
    arm.unlock_protective_stop()
    assert arm.safety_state() is SafetyState.NORMAL
    _back_to(arm, q0)
    np.testing.assert_allclose(arm.joint_positions(), q0, atol=5e-3)


def test_tracking_error_stops_the_motion(hw: CellHardware, rig: FaultRig) -> None:
    arm = hw.arm
    q0 = arm.joint_positions()
    with rig.holdback():
        with pytest.raises(TrackingError):
            arm.execute(_small_move(arm, 0.3, nominal=1.5))
        q = arm.joint_positions()
        hw.clock.sleep(0.2)
        np.testing.assert_allclose(arm.joint_positions(), q, atol=2e-3)  # stopped, not still streaming
    _back_to(arm, q0)
    np.testing.assert_allclose(arm.joint_positions(), q0, atol=5e-3)


def test_gripper_closes_on_an_object(hw: CellHardware, rig: FaultRig) -> None:
    g = hw.gripper
    s = g.specs
    g.open()
    with rig.object_between_jaws() as width:
        r = g.close(speed=s.max_speed / 2, force=min(60.0, s.max_force))
        assert r.object_detected, r
        assert s.min_width + 0.006 < r.width < s.max_width - 0.003
        if width is not None:
            assert r.width == pytest.approx(width, abs=0.004)
        assert g.width() == pytest.approx(r.width, abs=1e-3)
        r = g.open()
    assert not r.object_detected and r.width > s.max_width - 0.003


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


def test_camera_frame_after_a_motion_shows_the_scene_after_it(hw: CellHardware) -> None:
    """A capture after a motion is stamped, on the cell's clock, no earlier than when the arm came
    to rest and no later than now: a frame buffered from before the motion shows a scene that is no
    longer there (the arm in view, an object since taken), and PERCEIVE refuses it."""
    arm, cameras = hw.arm, [hw.camera, *hw.extra_cameras.values()]
    q0 = arm.joint_positions()
    for cam in cameras:
        cam.capture()  # the scene before the motion: what a camera that buffers would hand back next
    try:
        assert arm.execute(_small_move(arm, 0.1)).completed
        rest = hw.clock.now()
        for cam in cameras:
            frame = cam.capture()
            problem = frame_stamp_problem(frame.timestamp, rest, hw.clock.now())
            assert not problem, (
                f"camera {cam.specs.name}: captured after a motion that ended at {rest:.6f} s on the cell's "
                f"clock, the frame is {problem}: a frame from before the motion (buffered?), or stamped on "
                "another clock than CellHardware.clock"
            )
    finally:
        _back_to(arm, q0)


def test_clock_monotonic_and_sleeps(hw: CellHardware) -> None:
    a = hw.clock.now()
    hw.clock.sleep(0.05)
    b = hw.clock.now()
    assert b - a >= 0.05 - 1e-9
