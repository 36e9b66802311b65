"""The ur_robotiq cell factory wired to the loopback Robotiq server and the fake RTDE controller,
plus the RealSense frame conversions (no camera here)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fakes.robotiq_server import PHYSICAL_CLOSED, FakeRobotiqServer
from fakes.rtde import FakeController, fake_rtde_factory

from cell.config import CellConfig, load_config
from robots.errors import HardwareError, NotConnectedError, SafetyStopError
from robots.hal import CellHardware
from robots.hardware_backend import WallClock, make_backend
from robots.realsense import camera_pose, depth_to_metres, intrinsics_of
from robots.realsense.camera import import_realsense
from robots.settings.hardware import RealSenseConfig
from robots.types import JointTrajectory
from robots.ur.rtde_loader import MissingDriverError

HOME = np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0])


def _config(server: FakeRobotiqServer) -> CellConfig:
    return load_config(
        None,
        [
            "backend=ur_robotiq",
            "hardware.camera=none",
            f'hardware.robotiq.host="{server.host}"',
            f"hardware.robotiq.port={server.port}",
            f"hardware.robotiq.closed_count={PHYSICAL_CLOSED}",
            "hardware.robotiq.reply_timeout_s=2.0",  # a full suite's GC pauses reach 1.5 s under load
            'hardware.ur.host="ur-fake"',
        ],
    )


@pytest.fixture
def server() -> Iterator[FakeRobotiqServer]:
    with FakeRobotiqServer(object_at=100, activation_time=0.05) as srv:
        yield srv


@pytest.fixture
def robot() -> FakeController:
    return FakeController(q=HOME.copy())


@pytest.fixture
def cell(server: FakeRobotiqServer, robot: FakeController) -> Iterator[CellHardware]:
    c = make_backend(_config(server), rtde_factory=fake_rtde_factory(robot))
    yield c
    c.close()


def _traj(q0: np.ndarray, dq: np.ndarray, duration: float) -> JointTrajectory:
    t = np.linspace(0, duration, 30)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    return JointTrajectory(t, q0 + s[:, None] * dq, sd[:, None] * dq)


def test_pick_sequence_on_the_fake_cell(cell: CellHardware, robot: FakeController, server: FakeRobotiqServer) -> None:
    assert cell.backend_name == "ur_robotiq" and isinstance(cell.clock, WallClock)
    assert cell.gripper.open().width == pytest.approx(0.085)
    down = cell.arm.execute(_traj(HOME, np.array([0, 0.1, -0.1, 0, 0, 0]), 0.3))
    grip = cell.gripper.close()
    up = cell.arm.execute(_traj(down.final_positions, np.array([0, -0.1, 0.1, 0, 0, 0]), 0.3))
    assert grip.object_detected and 0.045 < grip.width < 0.05  # object_at 100 counts ~ 47 mm
    assert down.completed and up.completed
    np.testing.assert_allclose(up.final_positions, HOME, atol=1e-9)
    assert robot.servo_count == 2 * (int(np.ceil(0.3 * 500 - 1e-9)) + 1)
    # the world TCP pose comes from the measured joints
    assert cell.arm.tcp_pose()[0, 3] > 0.25
    with pytest.raises(HardwareError, match="no camera"):
        cell.camera.capture()


def test_protective_stop_mid_pick_surfaces_and_nothing_more_is_sent(cell: CellHardware, robot: FakeController) -> None:
    robot.protective_stop_at = 10
    with pytest.raises(SafetyStopError):
        cell.arm.execute(_traj(HOME, np.array([0, 0.1, -0.1, 0, 0, 0]), 0.3))
    assert robot.servo_count == 11


def test_close_disconnects_every_device(server: FakeRobotiqServer, robot: FakeController) -> None:
    c = make_backend(_config(server), rtde_factory=fake_rtde_factory(robot))
    c.close()
    assert robot.named("disconnect")
    with pytest.raises(NotConnectedError):
        c.arm.joint_positions()


def test_failed_gripper_connection_releases_the_arm(robot: FakeController) -> None:
    with FakeRobotiqServer() as srv:
        cfg = _config(srv)
    with pytest.raises(NotConnectedError, match="Robotiq"):
        make_backend(cfg, rtde_factory=fake_rtde_factory(robot))
    assert robot.named("disconnect")  # the arm opened first was closed again


def test_hardware_config_errors_name_the_field() -> None:
    from cell.config import ConfigError

    with pytest.raises(ConfigError, match=r"hardware.ur.control_rate_hz = 5000"):
        load_config(None, ["hardware.ur.control_rate_hz=5000"])
    with pytest.raises(ConfigError, match="workspace_min/workspace_max"):
        load_config(None, ["hardware.ur.workspace_min=[0.0, 0.0, 1.5]"])


# --- RealSense pieces -------------------------------------------------------------------------------


def test_depth_units_to_metres() -> None:
    raw = np.array([[0, 1000, 65535], [50, 2999, 3001]], dtype=np.uint16)
    d = depth_to_metres(raw, 0.001, 0.1, 3.0)
    assert d.dtype == np.float32
    np.testing.assert_allclose(d, [[0.0, 1.0, 0.0], [0.0, 2.999, 0.0]], atol=1e-6)


def test_intrinsics_from_rs_fields() -> None:
    class RsIntrinsics:  # the attribute names of pyrealsense2.intrinsics
        width, height, fx, fy, ppx, ppy = 640, 480, 615.0, 615.5, 320.5, 240.25

    K = intrinsics_of(RsIntrinsics())
    assert (K.width, K.height, K.fx, K.fy, K.cx, K.cy) == (640, 480, 615.0, 615.5, 320.5, 240.25)


def test_camera_pose_from_fields_and_file(tmp_path: Path) -> None:
    T = camera_pose(RealSenseConfig(position=(1.0, 0.0, 0.5), quat_xyzw=(1.0, 0.0, 0.0, 0.0)))
    np.testing.assert_allclose(T[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    f = tmp_path / "extrinsics.json"
    M = np.eye(4)
    M[:3, 3] = (0.2, 0.3, 0.9)
    f.write_text(json.dumps({"T_world_camera": M.tolist()}))
    np.testing.assert_allclose(camera_pose(RealSenseConfig(extrinsics_file=str(f))), M)
    f.write_text(json.dumps((2 * np.eye(4)).tolist()))
    with pytest.raises(HardwareError, match="not a rigid transform"):
        camera_pose(RealSenseConfig(extrinsics_file=str(f)))
    with pytest.raises(HardwareError, match="camera pose is unknown"):
        camera_pose(RealSenseConfig())
    for bad, says in ((float("nan"), "not every entry is finite"), (650.0, "millimetres written as metres")):
        M[1, 3] = bad  # a translation the rotation checks never look at
        f.write_text(json.dumps(M.tolist()))  # Python's json writes and reads NaN
        with pytest.raises(HardwareError, match=says):
            camera_pose(RealSenseConfig(extrinsics_file=str(f)))


def test_the_camera_is_checked_against_the_robots_base_not_the_world_origin() -> None:
    """A lab's world origin may be a room corner: a camera 0.95 m from a base at (4.2, 2, 0) was
    refused as "5.6 m from the world origin"."""
    cam = RealSenseConfig(position=(5.15, 2.0, 0.75), quat_xyzw=(1.0, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(camera_pose(cam, np.array([4.2, 2.0, 0.0]))[:3, 3], (5.15, 2.0, 0.75))
    with pytest.raises(HardwareError, match="from the world origin"):
        camera_pose(cam)
    with pytest.raises(HardwareError, match=r"6\.9 m from the robot.s base at \(12\.0, 2\.0, 0\.0\) m"):
        camera_pose(cam, np.array([12.0, 2.0, 0.0]))


def test_a_malformed_extrinsics_file_is_refused_by_name(tmp_path: Path) -> None:
    """A ragged matrix, a file in another encoding, a dict of rows, numbers written as strings: a
    numpy or codec traceback ("backend failed to start: ValueError ...") without the file's name."""
    f = tmp_path / "extrinsics.json"
    rows = np.eye(4).tolist()
    bad_json = (
        json.dumps(rows[:3] + [[0.0, 0.0, 1.0]]),
        json.dumps({"T_world_camera": {"r0": rows[0]}}),
        json.dumps([[str(v) for v in r] for r in rows]),
        json.dumps([[True, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
        json.dumps([[10**400, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
    )
    for text in bad_json:
        f.write_text(text)
        with pytest.raises(
            HardwareError, match=r"extrinsics_file .*extrinsics\.json: expected a 4x4 matrix of numbers"
        ):
            camera_pose(RealSenseConfig(extrinsics_file=str(f)))
    f.write_bytes('{"T_world_camera": "caméra"}'.encode("latin-1"))
    with pytest.raises(HardwareError, match=r"extrinsics\.json is not valid JSON"):
        camera_pose(RealSenseConfig(extrinsics_file=str(f)))


def test_missing_pyrealsense2_is_a_clear_error() -> None:
    try:
        import pyrealsense2  # noqa: F401
    except ImportError:
        with pytest.raises(MissingDriverError, match=r"pip install 'cell\[realsense\]'"):
            import_realsense()
    else:
        pytest.skip("pyrealsense2 is installed here")


@pytest.mark.slow  # librealsense scans USB (about 15 s here)
def test_real_pyrealsense2_without_a_device_is_a_clear_error() -> None:
    rs = pytest.importorskip("pyrealsense2")
    if len(rs.context().query_devices()) > 0:
        pytest.skip("a RealSense is connected")
    from robots.realsense import RealSenseCamera

    with pytest.raises(NotConnectedError, match="cannot start the RealSense"):
        RealSenseCamera(RealSenseConfig(position=(1.0, 0.0, 1.0), quat_xyzw=(1.0, 0.0, 0.0, 0.0)), WallClock())


def test_example_hardware_config_loads() -> None:
    path = Path(__file__).resolve().parents[1] / "examples" / "ur_robotiq.toml"
    cfg = load_config(path)
    assert cfg.backend == "ur_robotiq" and cfg.hardware.ur.model == "ur5"
    assert cfg.hardware.robotiq.port == 63352 and cfg.robot.velocity_scale == 0.25


def test_a_round_does_not_open_jaws_that_may_hold_something(server: FakeRobotiqServer, robot: FakeController) -> None:
    """A run stopped in the carry to the bin (an e-stop, a lost link) leaves an object in the jaws
    with the arm in the air; the resumed run's first round opened them there, before the move home."""
    from cell.errors import UserError
    from cell.experiment.hardware.operator import OperatorScene, TerminalOperator
    from cell.supervisor.stages import RealStages

    cfg = _config(server)
    robot.q = HOME + np.array([-0.5, -0.15, 0.1, 0.0, 0.0, 0.0])  # stopped on the way to the bin
    cell = make_backend(cfg, rtde_factory=fake_rtde_factory(robot))
    try:
        assert cell.gripper.close().object_detected
        stages = RealStages(cfg, cell, scorer=lambda g, c: np.zeros(len(g)))
        scene = OperatorScene(cell, cfg, stages, TerminalOperator(yes=True, say=lambda s: None))
        sent = len(server.commands())
        with pytest.raises(UserError, match=r"jaws are at 4\d\.\d mm.*something may be held"):
            scene.reset(cfg.scene.seed)
        assert not [c for c in server.commands()[sent:] if c.startswith("SET POS")]  # not opened
        assert cell.gripper.width() < 0.05 and robot.servo_count == 0  # still held, not moved
        cell.gripper.open()
        scene.reset(cfg.scene.seed)  # empty jaws: the round goes home as before
        assert robot.servo_count > 0
    finally:
        cell.close()
