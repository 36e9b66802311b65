"""The virtual cell's devices (robots/virtual), driven by the real drivers of the ur_robotiq
backend: ur-rtde's interfaces move the simulated UR5 one control period per servoJ, the URCap
socket drives the simulated 2F-85, and the RealSense pipeline serves the simulated camera."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from cell.config import CellConfig, load_config
from robots.errors import HardwareError, NotConnectedError, SafetyStopError
from robots.hal import CellHardware
from robots.hardware_backend import make_backend
from robots.sim.camera import look_at
from robots.types import JointTrajectory
from robots.ur import URArm
from robots.virtual.rtde import VirtualController, VirtualRTDEControl, VirtualRTDEReceive

VIRTUAL = Path(__file__).resolve().parents[1] / "examples" / "virtual_cell.toml"


def _config(*overrides: str) -> CellConfig:
    return load_config(VIRTUAL, list(overrides))


@pytest.fixture(scope="module")
def hw() -> Iterator[CellHardware]:
    cell = make_backend(_config())
    yield cell
    cell.close()


def _controller(hw: CellHardware) -> VirtualController:
    assert isinstance(hw.arm, URArm) and isinstance(hw.arm.control, VirtualRTDEControl)
    return hw.arm.control.controller


def _move(q0: np.ndarray, dq: np.ndarray, duration: float) -> JointTrajectory:
    t = np.linspace(0, duration, 40)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    return JointTrajectory(t, q0 + s[:, None] * dq, sd[:, None] * dq)


def test_virtual_interfaces_speak_the_real_ur_rtde_api() -> None:
    rtde_control = pytest.importorskip("rtde_control")
    rtde_receive = pytest.importorskip("rtde_receive")
    for fake, real in (
        (VirtualRTDEControl, rtde_control.RTDEControlInterface),
        (VirtualRTDEReceive, rtde_receive.RTDEReceiveInterface),
    ):
        public = [n for n in vars(fake) if not n.startswith("_") and callable(getattr(fake, n))]
        missing = [n for n in public if not hasattr(real, n)]
        assert not missing, f"{fake.__name__} has methods the real {real.__name__} lacks: {missing}"


def test_servoj_stream_drives_the_simulated_arm(hw: CellHardware) -> None:
    ctl = _controller(hw)
    q0 = hw.arm.joint_positions()
    n0, t0 = ctl.state.servo_count, hw.clock.now()
    traj = _move(q0, np.array([0.3, 0.1, -0.1, 0.0, 0.0, 0.2]), 1.0)
    res = hw.arm.execute(traj)
    assert res.completed and res.max_tracking_error < 0.01
    np.testing.assert_allclose(hw.arm.joint_positions(), traj.positions[-1], atol=2e-3)
    stream = hw.arm.last_stream  # type: ignore[attr-defined]
    assert ctl.state.servo_count - n0 == len(stream)  # one servoJ per control period (125 Hz)
    assert hw.clock.now() - t0 == pytest.approx(len(stream) / 125.0, abs=0.01)  # simulated time
    # the TCP the driver reports (nominal DH model) is where the simulator has it
    np.testing.assert_allclose(hw.arm.tcp_pose()[:3, 3], _controller(hw).cell.world.link_pose("tcp")[:3, 3], atol=2e-3)
    back = hw.arm.execute(_move(hw.arm.joint_positions(), q0 - hw.arm.joint_positions(), 1.0))
    assert back.completed


def test_speed_slider_is_respected_and_a_bad_reading_stops(hw: CellHardware) -> None:
    ctl = _controller(hw)
    q0 = hw.arm.joint_positions()
    dq = np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    try:
        ctl.state.speed_fraction = 0.4  # the pendant's slider at 40%
        n0, t0 = ctl.state.servo_count, hw.clock.now()
        res = hw.arm.execute(_move(q0, dq, 0.8))
        periods, took = ctl.state.servo_count - n0, hw.clock.now() - t0
        assert res.completed
        np.testing.assert_allclose(hw.arm.joint_positions(), q0 + dq, atol=2e-3)  # the same path
        assert periods == pytest.approx(len(hw.arm.last_stream) / 0.4, rel=0.02)  # type: ignore[attr-defined]
        assert took == pytest.approx(0.8 / 0.4, rel=0.05)
        ctl.state.speed_fraction = float("nan")
        n0 = ctl.state.servo_count
        with pytest.raises(HardwareError, match="speed slider nan"):
            hw.arm.execute(_move(hw.arm.joint_positions(), -dq, 0.8))
        assert ctl.state.servo_count - n0 == 1  # stopped after the first period
    finally:
        ctl.state.speed_fraction = 1.0


def test_gripper_over_the_urcap_socket(hw: CellHardware) -> None:
    closed = hw.gripper.close()
    assert not closed.object_detected and closed.width < 0.004
    opened = hw.gripper.open()
    assert not opened.object_detected and opened.width == pytest.approx(0.085, abs=1e-3)


def test_frames_come_through_the_realsense_path(hw: CellHardware) -> None:
    cell = _controller(hw).cell
    frame = hw.camera.capture()
    with cell.lock:
        sim = cell.camera.capture()
    cfg = _config().camera
    np.testing.assert_allclose(frame.T_world_camera, look_at(np.array(cfg.eye), np.array(cfg.target)), atol=1e-6)
    assert frame.intrinsics == sim.intrinsics and frame.depth.dtype == np.float32
    np.testing.assert_array_equal(frame.rgb, sim.rgb)
    valid = sim.depth > 0
    np.testing.assert_array_equal(frame.depth > 0, valid)
    assert np.max(np.abs(frame.depth[valid] - sim.depth[valid])) <= 0.0005 + 1e-6  # z16 at 1 mm


def test_a_stale_or_blind_frame_is_a_sensor_fault(hw: CellHardware) -> None:
    """A camera that hands back its last frame again (a stalled pipeline) showed a scene that is no
    longer there: before, an old frame of the empty table read as 'area clear' with objects on it.
    A frame with no valid depth pixel (a covered lens) ended rounds as perception failures."""
    from robots.errors import SensorError

    pipeline = hw.camera._pipeline  # type: ignore[attr-defined]
    hw.camera.capture()
    last = pipeline.wait_for_frames()
    real_wait = pipeline.wait_for_frames
    pipeline.wait_for_frames = lambda timeout_ms=0: last  # the device repeats that frame
    try:
        hw.camera.capture()  # its number is newer than the last capture's
        with pytest.raises(SensorError, match=r"stale frame \(frame number \d+ again\)"):
            hw.camera.capture()
    finally:
        pipeline.wait_for_frames = real_wait
    hw.camera.capture()  # fresh frames are taken again
    pipeline.frames = 0  # the device's counter restarts (D400 firmware does now and then): not stale
    hw.camera.capture()
    hw.camera.capture()
    blind = real_wait()
    blind._depth._data = np.zeros_like(blind._depth._data)  # noqa: SLF001 - no return anywhere
    pipeline.wait_for_frames = lambda timeout_ms=0: blind
    try:
        with pytest.raises(SensorError, match="no depth pixel within"):
            hw.camera.capture()
    finally:
        pipeline.wait_for_frames = real_wait


def test_a_size_the_virtual_camera_does_not_render_is_refused() -> None:
    with pytest.raises(NotConnectedError, match="Couldn't resolve requests"):
        make_backend(_config("hardware.realsense.width=320"))


def test_pressing_on_the_bin_is_a_protective_stop(hw: CellHardware) -> None:
    """The controller's force monitoring: the closed fingers driven down onto the bin's wall."""
    from cell.planning.kinematics import kinematics_from_config

    cfg = _config()
    kin = kinematics_from_config(cfg)
    hw.gripper.close()
    bx, by, _ = cfg.world.bin_center
    wall_x = bx + cfg.world.bin_size[0] / 2 - cfg.world.bin_wall / 2

    def tcp_at(z: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = np.stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], axis=1)  # approach down
        T[:3, 3] = (wall_x, by, z)
        return T

    q = hw.arm.joint_positions()
    above = kin.ik_nearest(tcp_at(0.25), q)
    into = kin.ik_nearest(tcp_at(0.05), above)
    assert above is not None and into is not None
    slow = float(np.max(np.abs(above - q))) * 2.0 + 1.0  # s: well inside the velocity limits
    hw.arm.execute(_move(q, above - q, slow))
    ctl = _controller(hw)
    with pytest.raises(SafetyStopError, match="PROTECTIVE_STOP"):
        hw.arm.execute(_move(above, into - above, 2.0))
    assert "bin" in ctl.state.events[-1]
    # unlocked on the pendant (here: by hand), the arm moves again
    ctl.state.safety_mode = 1
    ctl.state.program_running = True
    hw.gripper.open()
    assert hw.arm.execute(_move(hw.arm.joint_positions(), above - hw.arm.joint_positions(), 1.0)).completed
    assert hw.arm.execute(_move(above, q - above, slow)).completed


def test_contact_detection_watches_the_direction_it_was_given(hw: CellHardware) -> None:
    """ur-rtde's startContactDetection(direction): contacts against that direction (base frame)
    stop the motion; an all-zero direction watches every direction."""
    ctl = _controller(hw)
    control = hw.arm.control
    R = ctl.cell.world.T_world_base[:3, :3]
    down_base = R.T @ np.array([0.0, 0.0, -1.0])
    try:
        assert control.startContactDetection([*down_base.tolist(), 0.0, 0.0, 0.0])
        assert np.allclose(ctl.state.contact_direction, down_base)
        assert ctl._detects(np.array([0.0, 0.0, 20.0]))  # pushed up against a downward motion
        assert not ctl._detects(np.array([20.0, 0.0, 0.0]))  # a side force across it
        assert not ctl._detects(np.array([0.0, 0.0, -20.0]))  # pulled along it
        assert np.allclose(ctl.base_force(np.array([0.0, 0.0, 20.0])), R.T @ [0.0, 0.0, 20.0])
        assert control.startContactDetection()  # ur-rtde's default: all directions
        assert ctl._detects(np.array([20.0, 0.0, 0.0]))
        assert not ctl._detects(np.array([5.0, 0.0, 0.0]))  # below the controller's threshold
    finally:
        control.stopContactDetection()
