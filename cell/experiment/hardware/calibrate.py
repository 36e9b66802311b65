"""``cell calibrate``: where the camera is, from a ChArUco board the gripper holds.

The operator mounts the board; the arm moves through N poses (from ``calibration.joint_poses`` or
generated inside the camera's view), each planned against the table and the bin and checked by the
arm like every other motion; at each pose the board is detected in the RGB frame; the camera's
pose in the world is solved (``cell.experiment.hardware.calibration``), the residual of every pose
reported, and the file written atomically, or the calibration refused with the numbers.

A generated pose puts the board's centre near ``calibration.view_center`` facing the camera (as far
as the camera's configured pose says, which only has to be roughly right; the first time, set it by
eye), turned up to ``calibration.tilt_deg`` and spread by ``calibration.view_spread``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from cell.config import CellConfig
from cell.config.calibration import CalibrationConfig
from cell.errors import UserError
from cell.execution.contact import NoContactPolicy
from cell.execution.retreat import retreat_home
from cell.experiment.hardware import calibration as C
from cell.planning.grasp_motion import arm_limits_from_specs, plan_joint_motion
from cell.planning.kinematics import Kinematics, kinematics_from_config
from cell.planning.paths import PathError
from cell.planning.scene import scene_from_config
from cell.planning.timing import TimingError
from robots.errors import InvalidTrajectoryError
from robots.hal import CellHardware
from robots.types import FloatArray


class BoardMount(Protocol):
    def mount_board(self, image: np.ndarray, size: tuple[float, float], T_tcp_board: FloatArray) -> None:
        """The board goes into the gripper (the operator's part)."""

    def say(self, text: str) -> None: ...


def nominal_T_tcp_board(cfg: CalibrationConfig) -> FloatArray:
    """The board as mounted: its printed face looks along the TCP's y (the closing axis), its rows
    run along the approach from ``board_offset`` past the TCP, centred across. Only used to aim the
    poses: the solution measures the real mount."""
    w, _ = C.board_size(cfg)
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])  # board x=-z, y=x, z=-y of the TCP
    T[:3, 3] = (cfg.board_offset, 0.0, w / 2)
    return T


def _rot(axis: FloatArray, angle: float) -> FloatArray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def board_poses(config: CellConfig, camera_at: FloatArray, rng: np.random.Generator) -> list[FloatArray]:
    """T_world_tcp of ``calibration.poses`` poses that show the board to a camera at ``camera_at``."""
    cfg = config.calibration
    w, h = C.board_size(cfg)
    cx, cy = config.world.work_area_center
    centre = np.asarray(cfg.view_center or (cx, cy, config.world.table_top_z + 0.30), float)
    Y_inv = np.linalg.inv(nominal_T_tcp_board(cfg))
    out = []
    for _ in range(cfg.poses):
        c = centre + rng.uniform(-1.0, 1.0, 3) * cfg.view_spread
        n = (camera_at - c) / np.linalg.norm(camera_at - c)  # the printed face looks at the camera ...
        tilt_axis = np.cross(n, rng.normal(size=3))
        n = _rot(tilt_axis, np.radians(rng.uniform(-1.0, 1.0) * cfg.tilt_deg)) @ n  # ... give or take a tilt
        down = np.array([0.0, 0.0, -1.0]) - n * -n[2]
        y_b = _rot(n, np.radians(rng.uniform(-30.0, 30.0))) @ (down / np.linalg.norm(down))  # rows hang down
        z_b = -n
        R = np.stack([np.cross(y_b, z_b), y_b, z_b], axis=1)
        T_board = np.eye(4)
        T_board[:3, :3], T_board[:3, 3] = R, c - R[:, 0] * w / 2 - R[:, 1] * h / 2
        out.append(T_board @ Y_inv)
    return out


@dataclass
class PoseResult:
    index: int
    reached: bool
    why: str = ""
    detection: C.Detection | None = None
    T_world_tcp: FloatArray | None = None


def _targets(config: CellConfig, kin: Kinematics, hw: CellHardware) -> list[tuple[FloatArray | None, str]]:
    """(joint goal or None, why not) per pose."""
    cfg = config.calibration
    if cfg.joint_poses:
        return [(np.asarray(q, float), "") for q in cfg.joint_poses]
    rng = np.random.default_rng(cfg.seed)
    camera_at = hw.camera.capture().T_world_camera[:3, 3]  # the configured pose: only roughly right
    goals, seed = [], np.asarray(config.robot.home, float)
    for T in board_poses(config, camera_at, rng):
        q = kin.ik_nearest(T, seed)
        goals.append((q, "" if q is not None else f"no IK for the TCP at {np.round(T[:3, 3], 3).tolist()}"))
    return goals


def _visit(hw: CellHardware, config: CellConfig, scene: Any, q_goal: FloatArray) -> str:
    """Move to ``q_goal`` (planned, checked); returns why not, or ''."""
    q = hw.arm.joint_positions()
    try:
        traj = plan_joint_motion(scene, q, q_goal, config, limits=arm_limits_from_specs(hw.arm.specs))
        res = hw.arm.execute(traj)
    except (PathError, TimingError, InvalidTrajectoryError) as exc:
        return f"{type(exc).__name__}: {exc}"
    return "" if res.completed else f"stopped: {res.stop_reason}"


def calibrate(
    hw: CellHardware, config: CellConfig, out: Path, operator: BoardMount, say: Callable[[str], None]
) -> C.Solution:
    cfg = config.calibration
    board = C.make_board(cfg)
    kin = kinematics_from_config(config)
    operator.mount_board(C.board_image(cfg), C.board_size(cfg), nominal_T_tcp_board(cfg))
    scene = scene_from_config(kin, config, None)
    home = np.asarray(config.robot.home, float)
    T_prior = hw.camera.capture().T_world_camera  # the configured pose: roughly right, checked against
    results: list[PoseResult] = []
    for i, (q_goal, why) in enumerate(_targets(config, kin, hw)):
        why = why or _visit(hw, config, scene, q_goal)  # type: ignore[arg-type]
        r = PoseResult(i, not why, why)
        if r.reached:
            hw.clock.sleep(cfg.settle_s)
            r.T_world_tcp = hw.arm.tcp_pose()
            r.detection = C.detect(hw.camera.capture(), board, cfg.min_corners)
            r.why = "" if r.detection is not None else "board not detected"
        results.append(r)
        say(f"pose {i}: " + (f"{r.detection.corners} corners" if r.detection else r.why))
    back = retreat_home(hw.arm, scene, home, config, contact=NoContactPolicy()).result
    if not back.completed:
        raise UserError(f"calibration stopped: the arm did not get home ({back.stop_reason}); nothing written")
    seen = [r for r in results if r.detection is not None]
    sol = None
    if len(seen) >= max(3, cfg.min_poses):
        C.check_poses([r.T_world_tcp for r in seen], cfg)  # type: ignore[misc]
        sol = C.solve([r.T_world_tcp for r in seen], [r.detection for r in seen])  # type: ignore[misc]
    C.check(sol, len(seen), len(results), cfg)
    assert sol is not None
    C.check_prior(sol, T_prior, cfg)
    poses = []
    for r in results:
        row: dict[str, Any] = {"pose": r.index, "used": r.detection is not None, "why": r.why or None}
        if r.detection is not None:
            k = seen.index(r)
            row.update(
                corners=r.detection.corners,
                reprojection_px=round(r.detection.reprojection_px, 3),
                residual_px=round(sol.residual_px[k], 3),
                residual_mm=round(sol.residual_mm[k], 3),
                along_mm=round(sol.along_mm[k], 3),
                across_mm=round(sol.across_mm[k], 3),
                distance_m=round(sol.distance_m[k], 4),
                residual_deg=round(sol.residual_deg[k], 4),
            )
        poses.append(row)
    C.write_calibration(out, sol, poses, config.camera.name, f"{cfg.dictionary} {cfg.squares[0]}x{cfg.squares[1]}")
    return sol


def calibration_config(config: CellConfig) -> CellConfig:
    """The config the cell is opened with to calibrate: the camera's pose is what is measured, so
    an extrinsics file that does not exist yet is left out, and the rough pose in
    ``hardware.realsense.position``/``quat_xyzw`` aims the board."""
    rs = config.hardware.realsense
    if rs.extrinsics_file is not None and Path(rs.extrinsics_file).is_file():
        return config  # an earlier calibration aims best
    if rs.position is None or rs.quat_xyzw is None:
        raise UserError(
            "cell calibrate aims the board at the camera: set hardware.realsense.position and quat_xyzw roughly "
            "(by eye, within some 10 cm and 15 degrees), or extrinsics_file to an earlier calibration"
        )
    hw = config.hardware.model_copy(update={"realsense": rs.model_copy(update={"extrinsics_file": None})})
    return config.model_copy(update={"hardware": hw})
