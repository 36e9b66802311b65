"""`cell calibrate`: eye-to-hand calibration with a ChArUco board on the gripper (OpenCV's aruco
module and robot-world/hand-eye solver, refined on the corners' reprojection error).

In simulation: the board is a textured thin plate the virtual cell's TCP carries (clamped a little
off its nominal mount), rendered by the simulated camera with depth noise on, at poses the arm
reaches through planned, checked motions of the real UR driver; the recovered T_world_camera must
be within 3 mm and 0.3 degrees of the simulator's camera."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cell.config import load_config
from cell.config.calibration import CalibrationConfig
from cell.errors import UserError
from cell.experiment.hardware import calibration as C
from robots.sim.camera import look_at
from robots.types import CameraFrame, CameraIntrinsics

VIRTUAL = Path(__file__).resolve().parents[1] / "examples" / "virtual_cell.toml"


def _random_pose(rng: np.random.Generator, scale: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3) * 0.4).as_matrix()
    T[:3, 3] = rng.normal(size=3) * scale
    return T


def test_solve_recovers_both_unknowns_from_exact_views() -> None:
    rng = np.random.default_rng(1)
    X = _random_pose(rng, 0.5)  # T_camera_world
    Y = _random_pose(rng, 0.1)  # T_tcp_board
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    obj = np.array([[x, y, 0.0] for x in np.linspace(0, 0.15, 4) for y in np.linspace(0, 0.2, 5)])
    B, dets = [], []
    while len(B) < 8:
        b = _random_pose(rng, 0.3)
        T = X @ b @ Y
        p = obj @ T[:3, :3].T + T[:3, 3]
        if np.any(p[:, 2] < 0.2):
            continue  # behind or too near the camera
        uv = (p @ K.T)[:, :2] / (p @ K.T)[:, 2:]
        B.append(b)
        dets.append(C.Detection(T, len(obj), 0.0, obj, uv, K))
    sol = C.solve(B, dets)
    np.testing.assert_allclose(sol.T_world_camera, np.linalg.inv(X), atol=1e-6)
    np.testing.assert_allclose(sol.T_tcp_board, Y, atol=1e-6)
    assert max(sol.residual_px) < 1e-3 and max(sol.residual_mm) < 1e-3


def test_the_board_is_detected_in_its_own_image() -> None:
    cfg = CalibrationConfig()
    img = C.board_image(cfg, px_per_m=2000.0)
    rgb = np.stack([np.pad(img, 40, constant_values=255)] * 3, axis=-1)
    K = CameraIntrinsics(rgb.shape[1], rgb.shape[0], 1000.0, 1000.0, rgb.shape[1] / 2, rgb.shape[0] / 2)
    frame = CameraFrame(
        rgb=rgb, depth=np.zeros(rgb.shape[:2], np.float32), intrinsics=K, T_world_camera=np.eye(4), timestamp=0.0
    )
    det = C.detect(frame, C.make_board(cfg), cfg.min_corners)
    assert det is not None and det.corners == (cfg.squares[0] - 1) * (cfg.squares[1] - 1)
    assert det.reprojection_px < 0.5


def _sol(px: list[float], along: list[float], across: list[float], z: float = 0.6) -> C.Solution:
    return C.Solution(
        np.eye(4), np.eye(4), residual_px=px, residual_mm=[abs(a) for a in along], residual_deg=[0.1] * len(px),
        along_mm=along, across_mm=across, distance_m=[z] * len(px),
    )  # fmt: skip


def test_a_bad_calibration_is_refused_with_the_numbers() -> None:
    cfg = CalibrationConfig()
    with pytest.raises(UserError, match=r"detected at 5 of 12 poses \(calibration.min_poses = 8\); nothing written"):
        C.check(None, 5, 12, cfg)
    with pytest.raises(UserError, match=r"reprojection residual 2.50 px > calibration.max_reprojection_px = 1.5 .*"
                       r"0.40 px/\+1.0 mm along/0.2 mm across at 0.60 m, 2.50 px/-1.0 mm along"):  # fmt: skip
        C.check(_sol([0.4, 2.5], [1.0, -1.0], [0.2, 0.1]), 9, 12, cfg)
    with pytest.raises(UserError, match=r"pose 1's board 6.0 mm off across the line of sight > calibration.max_res"):
        C.check(_sol([0.4, 0.5], [1.0, -1.0], [0.2, 6.0]), 9, 12, cfg)
    with pytest.raises(UserError, match=r"pose 0's board \+8.0 mm off along the line of sight, 0.60 m away > 7.2 mm"):
        C.check(_sol([0.4, 0.5], [8.0, -7.0], [0.2, 0.1]), 9, 12, cfg)
    C.check(_sol([0.4, 0.5], [8.0, -7.0], [0.2, 0.1], z=0.9), 9, 12, cfg)  # 16.2 mm at 0.9 m
    nan = float("nan")  # a NaN residual, first or not, fails the test (Python's max dropped a later one)
    for px, mm in (([0.1, nan], [1.0, 1.0]), ([nan, 0.1], [1.0, 1.0]), ([0.1, 0.1], [1.0, nan])):
        with pytest.raises(UserError, match="calibration refused: a residual is missing or not finite"):
            C.check(_sol(px, mm, [0.1, 0.1]), 9, 12, cfg)
    sol = _sol([0.1, 0.1], [1.0, 1.0], [0.1, 0.1])
    sol.T_world_camera[0, 3] = nan
    with pytest.raises(UserError, match="calibration refused: the solution is not finite"):
        C.check(sol, 9, 12, cfg)
    sol = C.Solution(np.eye(4), np.eye(4), residual_px=[0.1], residual_mm=[0.1], residual_deg=[0.1])
    with pytest.raises(UserError, match="calibration refused: a residual is missing"):
        C.check(sol, 9, 12, cfg)


@pytest.mark.slow
def test_calibration_in_simulation_recovers_the_camera_pose(tmp_path: Path) -> None:
    from cell.experiment.calibrate import calibrate_command
    from robots.hardware_backend import make_backend
    from robots.realsense import camera_pose
    from robots.settings.hardware import RealSenseConfig

    out = tmp_path / "calib" / "camera.json"
    cfg = load_config(VIRTUAL, ["camera.depth_noise=true"])
    sol = calibrate_command(cfg, out)
    truth = look_at(np.array(cfg.camera.eye), np.array(cfg.camera.target))
    E = np.linalg.inv(truth) @ sol.T_world_camera
    assert np.linalg.norm(E[:3, 3]) < 0.003 and C.angle_deg(E[:3, :3]) < 0.3, (E, sol.residual_px)
    data = json.loads(out.read_text())
    used = [p for p in data["poses"] if p["used"]]
    assert len(used) >= cfg.calibration.min_poses and all("residual_px" in p for p in used)
    # the camera backend reads the file for T_world_camera
    np.testing.assert_allclose(camera_pose(RealSenseConfig(extrinsics_file=str(out))), sol.T_world_camera, atol=1e-8)
    hw = make_backend(load_config(VIRTUAL, [f'hardware.realsense.extrinsics_file="{out}"']))
    try:
        np.testing.assert_allclose(hw.camera.capture().T_world_camera, sol.T_world_camera, atol=1e-8)
    finally:
        hw.close()


@pytest.mark.slow
def test_too_few_views_are_refused_and_nothing_is_written(tmp_path: Path) -> None:
    from cell.experiment.calibrate import calibrate_command

    out = tmp_path / "camera.json"
    with pytest.raises(UserError, match=r"calibration refused: the board was detected at \d of 4 poses"):
        calibrate_command(load_config(VIRTUAL, ["calibration.poses=4"]), out)
    assert not out.exists() and not list(tmp_path.iterdir())


def _turned_about(axis: np.ndarray, angles: np.ndarray) -> list[np.ndarray]:
    from scipy.spatial.transform import Rotation

    out = []
    for a in angles:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(axis * a).as_matrix() @ Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix()
        T[:3, 3] = [0.5 + 0.02 * a, 0.0, 0.4]
        out.append(T)
    return out


def test_poses_turning_about_one_axis_are_refused() -> None:
    """A review's case: twelve poses moving one joint gave residuals of 0.3 px / 1.2 mm and a camera
    2.6 m off, written. Turns about one axis leave the camera's position along it free."""
    cfg = CalibrationConfig()
    one = _turned_about(np.array([0.0, 0.0, 1.0]), np.linspace(-0.6, 0.6, 12))
    assert C.rotation_spread_deg(one) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(UserError, match=r"turned about one axis only .* at most 0.0 deg apart"):
        C.check_poses(one, cfg)
    with pytest.raises(UserError, match="turned about one axis only"):
        C.check_poses(one[:1] * 8, cfg)  # no turn at all
    tilted = one[:6] + _turned_about(np.array([1.0, 0.0, 0.0]), np.array([0.4]))
    assert C.rotation_spread_deg(tilted) > 60.0
    C.check_poses(tilted, cfg)


def test_the_generated_poses_turn_about_many_axes() -> None:
    from cell.experiment.hardware.calibrate import board_poses

    cfg = load_config(VIRTUAL)
    for seed in range(4):
        poses = board_poses(cfg, np.array(cfg.hardware.realsense.position), np.random.default_rng(seed))
        assert C.rotation_spread_deg(poses[: cfg.calibration.min_poses]) > 60.0


def test_a_solution_far_from_the_rough_pose_is_refused() -> None:
    cfg = CalibrationConfig()
    rough = np.eye(4)
    sol = C.Solution(np.eye(4), np.eye(4), residual_px=[0.1], residual_mm=[0.5], residual_deg=[0.1])
    sol.T_world_camera[:3, 3] = [0.1, 0.1, 0.0]
    C.check_prior(sol, rough, cfg)  # 14 cm: a rough pose by eye is that far off
    sol.T_world_camera[:3, 3] = [0.0, 0.0, -2.6]
    with pytest.raises(UserError, match=r"camera 260.0 cm and 0.0 deg from the pose configured"):
        C.check_prior(sol, rough, cfg)
    sol.T_world_camera = np.diag([1.0, -1.0, -1.0, 1.0])  # turned 180 degrees (a board seen from behind)
    with pytest.raises(UserError, match=r"0.0 cm and 180.0 deg"):
        C.check_prior(sol, rough, cfg)


def test_the_solvers_own_failure_is_a_refusal() -> None:
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    obj = np.array([[x, y, 0.0] for x in (0.0, 0.1) for y in (0.0, 0.1)])
    T = np.eye(4)
    T[2, 3] = 0.5
    det = C.Detection(T, 4, 0.0, obj, np.zeros((4, 2)), K)
    with pytest.raises(UserError, match="OpenCV's hand-eye solver failed"):
        C.solve([np.eye(4)] * 3, [det] * 3)  # the same pose three times: nothing to solve


def test_calibrate_runs_the_hardware_start_checks_before_moving(tmp_path: Path) -> None:
    """Before: with robot.home and the workspace box unset (their defaults describe the simulator)
    `cell run` refused to start, but `cell calibrate` moved through its poses and wrote a file."""
    from cell.experiment.calibrate import calibrate_command

    text = "\n".join(
        line
        for line in VIRTUAL.read_text().splitlines()
        if not line.startswith(("home =", "workspace_m", "confirmed_defaults"))
    )
    cfg_file = tmp_path / "unset.toml"
    cfg_file.write_text(text)
    out = tmp_path / "camera.json"
    with pytest.raises(UserError, match=r"(?s)robot.home = .* simulated cell's default.*workspace_min = "):
        calibrate_command(load_config(cfg_file), out)
    assert not out.exists()


_K_D435 = np.array([[617.0, 0.0, 320.0], [0.0, 617.0, 240.0], [0.0, 0.0, 1.0]])  # 640 x 480, 42.5 deg


def _rows_seen(corners: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Which corners a view detects: 3 to all of the board's rows of them, adjacent (a tilted or
    distant board loses a part of it: the virtual cell's views saw 11 to 24 of 24)."""
    rows = np.unique(np.round(corners[:, 1], 6))
    k = int(rng.integers(3, rows.size + 1))
    start = int(rng.integers(0, rows.size - k + 1))
    return np.isin(np.round(corners[:, 1], 6), rows[start : start + k])


def _views(
    distance: float, seed: int, *, printed: float = 1.0, poses: int = 12, noise_px: float = 0.3
) -> tuple[np.ndarray, list[np.ndarray], list[C.Detection]]:
    """A camera ``distance`` m from the board's poses (spread 8 cm, turned up to 25 deg from facing
    it, as `cell calibrate` generates them), the default board's corners seen with ``noise_px`` of
    noise and located by the calibration's own PnP; a board printed at ``printed`` x its configured
    size. Returns T_world_camera and the TCP's poses and detections."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    corners = np.asarray(C.make_board(CalibrationConfig()).getChessboardCorners(), float)
    centre = np.array([0.5, 0.0, 0.3])
    cam = look_at(centre + distance * np.array([0.6, 0.0, 0.8]), centre)
    Y = _random_pose(rng, 0.05)  # T_tcp_board
    B, dets = [], []
    while len(B) < poses:
        turn = Rotation.from_rotvec(rng.uniform(-1, 1, 3) * np.radians([25, 25, 40])).as_matrix()
        T_world_board = np.eye(4)
        T_world_board[:3, :3] = cam[:3, :3] @ turn  # facing the camera, turned
        T_world_board[:3, 3] = centre + rng.uniform(-0.08, 0.08, 3) - T_world_board[:3, :3] @ corners.mean(axis=0)
        T = np.linalg.inv(cam) @ T_world_board
        seen = corners[_rows_seen(corners, rng)]
        p = (seen * printed) @ T[:3, :3].T + T[:3, 3]
        uv = (p @ _K_D435.T)[:, :2] / (p @ _K_D435.T)[:, 2:]
        det = C.pnp(seen, uv + rng.normal(scale=noise_px, size=uv.shape), _K_D435)
        assert det is not None
        B.append(T_world_board @ np.linalg.inv(Y))
        dets.append(det)
    return cam, B, dets


@pytest.mark.parametrize("distance", [0.6, 0.9, 1.2])
def test_an_accurate_calibration_is_written_at_any_distance(distance: float) -> None:
    """A review's case: a camera 0.87 m from the board, the solution 0.33 mm from the truth, was
    refused at 6.0 mm > max_residual_mm = 5: the residual was taken at the board's origin (its edge,
    moved by the view's poorly seen rotation) and a single view's depth error grows with distance."""
    cfg = CalibrationConfig()
    for seed in range(5):
        cam, B, dets = _views(distance, seed)
        sol = C.solve(B, dets)
        E = np.linalg.inv(cam) @ sol.T_world_camera
        assert np.linalg.norm(E[:3, 3]) < 0.003 * distance and C.angle_deg(E[:3, :3]) < 0.2  # accurate
        C.check(sol, len(B), len(B), cfg)


def _moved(T_world_camera: np.ndarray, along: float = 0.0, across: float = 0.0, turn_deg: float = 0.0) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    D = np.eye(4)
    D[:3, :3] = Rotation.from_rotvec([np.radians(turn_deg), 0.0, 0.0]).as_matrix()
    D[:3, 3] = [across, 0.0, along]  # in the camera's frame: z is its axis
    return T_world_camera @ D


@pytest.mark.parametrize("distance", [0.6, 0.9])
def test_a_wrong_calibration_is_refused_at_any_distance(distance: float) -> None:
    cfg = CalibrationConfig()
    for seed in range(3):
        _, B, dets = _views(distance, seed)
        good = C.solve(B, dets)
        C.check(good, len(B), len(B), cfg)
        wrong = {
            "8 mm along its axis": _moved(good.T_world_camera, along=0.008),
            "5 mm across it": _moved(good.T_world_camera, across=0.005),
            "turned 0.5 deg": _moved(good.T_world_camera, turn_deg=0.5),
        }
        for what, T in wrong.items():
            with pytest.raises(UserError, match=r"calibration refused: .*calibration\.max_") as err:
                C.check(C.evaluate(T, good.T_tcp_board, B, dets), len(B), len(B), cfg)
            assert "nothing written" in str(err.value), what
        # a board printed 3% small, solved with the configured size: at 0.9 m its reprojection
        # residual stays under 1.5 px; every view sees it farther than the solution puts it
        _, B, dets = _views(distance, seed, printed=0.97)
        with pytest.raises(UserError, match=r"calibration refused: .*every view off the same way"):
            C.check(C.solve(B, dets), len(B), len(B), cfg)


def test_a_refusal_says_what_was_compared_and_names_the_fields() -> None:
    _, B, dets = _views(0.9, 0)
    good = C.solve(B, dets)
    sol = C.evaluate(_moved(good.T_world_camera, along=0.012), good.T_tcp_board, B, dets)
    with pytest.raises(UserError) as err:
        C.check(sol, len(B), len(B), CalibrationConfig())
    msg = str(err.value)
    assert "every view off the same way along its line of sight" in msg, msg
    assert "calibration.max_depth_residual_mm_at_1m = 20.0 / sqrt(12)" in msg
    assert "a wrong calibration.square_length" in msg
    assert "the solution's board vs each view's own PnP board, at the centre of its detected corners" in msg
    assert "nothing written" in msg
