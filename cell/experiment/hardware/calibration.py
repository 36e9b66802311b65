"""Eye-to-hand calibration from a ChArUco board held by the gripper (OpenCV's aruco module and its
robot-world/hand-eye solver), without motion: the board, its detection in a frame, the solution
and its residuals, and the calibration file.

At pose i the camera sees the board at ``C_i = T_camera_board`` (PnP on the ChArUco corners) while
the arm reports ``B_i = T_world_tcp``. With the camera fixed and the board fixed on the TCP,
``C_i = X B_i Y`` for the unknown ``X = T_camera_world`` and ``Y = T_tcp_board``: OpenCV's
``calibrateRobotWorldHandEye`` with its "gripper" as the world frame and its "base" as the TCP.
OpenCV's closed form starts a least-squares fit of both on the corners' reprojection error. The
residual of a pose is the RMS reprojection error of its corners (px) under the solution, and how
far the centre of its detected corners is from where the solution puts it, split along and across
the camera's line of sight to it (mm; the angle is reported too, but a single view's rotation is
too noisy to judge by, and so is a point away from the corners it sees: the board's origin, at
its edge, moved with that rotation by up to 6 mm). A single view's PnP position is good across
its line of sight (a pixel there is z/f) but poor along it: its depth comes from the board's
apparent size, so its error grows with the square of the distance. The along-sight residual is
held to a limit that grows so (``calibration.max_depth_residual_mm_at_1m`` x z^2), and their
mean over the poses to that / sqrt(n): each view's depth error is its own, while a camera off
along its axis or a wrong board size moves every view the same way.
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from itertools import zip_longest
from math import nan
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cell.config.calibration import CalibrationConfig
from cell.errors import UserError
from robots.fileio import write_text_atomic
from robots.types import CameraFrame, CameraIntrinsics, FloatArray


def _cv2() -> Any:
    try:
        import cv2
    except ImportError as exc:
        raise UserError(
            f"cell calibrate needs OpenCV with the aruco module ({exc}): pip install opencv-contrib-python-headless"
        ) from None
    return cv2


def make_board(cfg: CalibrationConfig) -> Any:
    cv2 = _cv2()
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, cfg.dictionary))
    return cv2.aruco.CharucoBoard(tuple(cfg.squares), cfg.square_length, cfg.marker_length, d)


def board_size(cfg: CalibrationConfig) -> tuple[float, float]:
    return cfg.squares[0] * cfg.square_length, cfg.squares[1] * cfg.square_length


def board_image(cfg: CalibrationConfig, px_per_m: float = 4000.0) -> NDArray[np.uint8]:
    """The board to print (or to texture a simulated plate with), edge to edge."""
    w, h = board_size(cfg)
    return make_board(cfg).generateImage((round(w * px_per_m), round(h * px_per_m)), marginSize=0, borderBits=1)


def _K(k: CameraIntrinsics) -> NDArray[np.float64]:
    return np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Detection:
    T_camera_board: FloatArray
    corners: int
    reprojection_px: float  # RMS of the PnP fit
    object_points: FloatArray  # (N, 3) corners in the board frame
    image_points: FloatArray  # (N, 2) where they were seen (px)
    K: FloatArray  # 3x3 camera matrix


def detect(frame: CameraFrame, board: Any, min_corners: int) -> Detection | None:
    """The board's pose in the camera frame from the ChArUco corners of the RGB image, or None."""
    cv2 = _cv2()
    grey = cv2.cvtColor(np.ascontiguousarray(frame.rgb), cv2.COLOR_RGB2GRAY)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(grey)
    if ids is None or len(ids) < min_corners:
        return None
    obj, img = board.matchImagePoints(corners, ids)
    return pnp(obj.reshape(-1, 3), img.reshape(-1, 2), _K(frame.intrinsics))


def pnp(object_points: FloatArray, image_points: FloatArray, K: FloatArray) -> Detection | None:
    """The board's pose from its corners seen at ``image_points`` (px) with camera matrix ``K``, or None."""
    cv2 = _cv2()
    obj, img, dist = np.asarray(object_points, float), np.asarray(image_points, float), np.zeros(5)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.reshape(3)
    return Detection(T, len(obj), rms, obj, img, np.asarray(K, float))


def angle_deg(R: FloatArray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


@dataclass
class Solution:
    T_world_camera: FloatArray
    T_tcp_board: FloatArray
    residual_px: list[float] = field(default_factory=list)  # per pose: RMS reprojection of its corners
    residual_mm: list[float] = field(default_factory=list)  # per pose: corners' centre, model vs PnP
    residual_deg: list[float] = field(default_factory=list)  # per pose: board rotation, model vs PnP
    along_mm: list[float] = field(default_factory=list)  # per pose: residual_mm along the line of sight (signed)
    across_mm: list[float] = field(default_factory=list)  # per pose: residual_mm across it
    distance_m: list[float] = field(default_factory=list)  # per pose: camera to the corners' centre (PnP)


def _pose(x: FloatArray) -> FloatArray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.from_rotvec(x[:3]).as_matrix(), x[3:]
    return T


def _params(T: FloatArray) -> FloatArray:
    from scipy.spatial.transform import Rotation

    return np.concatenate([Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]])


def _project(X: FloatArray, B: FloatArray, Y: FloatArray, d: Detection) -> FloatArray:
    T = X @ B @ Y  # board -> camera
    p = d.object_points @ T[:3, :3].T + T[:3, 3]
    uv = p @ d.K.T
    return uv[:, :2] / uv[:, 2:3]


def solve(T_world_tcp: list[FloatArray], detections: list[Detection]) -> Solution:
    """OpenCV's closed form (``calibrateRobotWorldHandEye``), then both unknowns refined together
    on the reprojection error of every corner of every pose: a single pose's PnP rotation is poorly
    constrained (a small board far away), the corners of all poses together are not."""
    from scipy.optimize import least_squares

    cv2 = _cv2()
    B = [np.asarray(T, float) for T in T_world_tcp]
    C = [d.T_camera_board for d in detections]
    try:
        R_y, t_y, R_x, t_x = cv2.calibrateRobotWorldHandEye(
            [c[:3, :3] for c in C], [c[:3, 3:] for c in C], [b[:3, :3] for b in B], [b[:3, 3:] for b in B]
        )
    except cv2.error as exc:  # e.g. no rotation between the poses at all
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise UserError(f"calibration refused: OpenCV's hand-eye solver failed ({msg}); nothing written") from None
    X0, Y_inv = np.eye(4), np.eye(4)
    X0[:3, :3], X0[:3, 3] = R_x, np.asarray(t_x).reshape(3)  # T_camera_world
    Y_inv[:3, :3], Y_inv[:3, 3] = R_y, np.asarray(t_y).reshape(3)  # OpenCV's base2world: T_board_tcp

    def residuals(x: FloatArray) -> FloatArray:
        X, Y = _pose(x[:6]), _pose(x[6:])
        views = zip(B, detections, strict=True)
        return np.concatenate([(_project(X, b, Y, d) - d.image_points).ravel() for b, d in views])

    fit = least_squares(residuals, np.concatenate([_params(X0), _params(np.linalg.inv(Y_inv))]), method="lm")
    X, Y = _pose(fit.x[:6]), _pose(fit.x[6:])
    return evaluate(np.linalg.inv(X), Y, B, detections)


def evaluate(
    T_world_camera: FloatArray, T_tcp_board: FloatArray, T_world_tcp: list[FloatArray], detections: list[Detection]
) -> Solution:
    """A solution and its residual at every pose: the corners' reprojection, and the centre of the
    detected corners under the solution vs in that view alone, along and across the line of sight."""
    X, Y = np.linalg.inv(np.asarray(T_world_camera, float)), np.asarray(T_tcp_board, float)
    sol = Solution(np.asarray(T_world_camera, float), Y)
    for b, d in zip(T_world_tcp, detections, strict=True):
        model, view = X @ np.asarray(b, float) @ Y, d.T_camera_board
        err = _project(X, b, Y, d) - d.image_points
        sol.residual_px.append(float(np.sqrt(np.mean(np.sum(err**2, axis=1)))))
        centre = d.object_points.mean(axis=0)
        seen = view[:3, :3] @ centre + view[:3, 3]
        diff = model[:3, :3] @ centre + model[:3, 3] - seen
        z = float(np.linalg.norm(seen))
        along = float(diff @ seen) / z
        sol.along_mm.append(1000.0 * along)
        sol.across_mm.append(1000.0 * float(np.linalg.norm(diff - along * seen / z)))
        sol.residual_mm.append(1000.0 * float(np.linalg.norm(diff)))
        sol.distance_m.append(z)
        sol.residual_deg.append(angle_deg(view[:3, :3].T @ model[:3, :3]))
    return sol


def rotation_spread_deg(T_world_tcp: list[FloatArray], min_turn_deg: float = 5.0) -> float:
    """The largest angle (0-90 deg) between the axes of the board's turns from pose to pose (in the
    world). Eye-to-hand calibration fixes the camera only when the board turns about at least two
    different axes: turned about one (one joint moved) the residuals stay small while the camera's
    position along that axis is free (a review found a camera 2.6 m off, accepted). Pairs turned
    by less than ``min_turn_deg`` say nothing of an axis and are left out; 0 when fewer than two
    such pairs remain."""
    from scipy.spatial.transform import Rotation

    Rs = [np.asarray(T, float)[:3, :3] for T in T_world_tcp]
    axes = []
    for i, Ri in enumerate(Rs):
        for Rj in Rs[i + 1 :]:
            rv = Rotation.from_matrix(Rj @ Ri.T).as_rotvec()
            turn = float(np.linalg.norm(rv))
            if np.degrees(turn) >= min_turn_deg:
                axes.append(rv / turn)
    if len(axes) < 2:
        return 0.0
    A = np.asarray(axes)
    return float(np.degrees(np.arccos(np.clip(np.abs(A @ A.T), 0.0, 1.0).min())))


def check_poses(T_world_tcp: list[FloatArray], cfg: CalibrationConfig) -> None:
    """Refuse poses that cannot fix the camera, before solving."""
    spread = rotation_spread_deg(T_world_tcp)
    if not spread >= cfg.min_rotation_spread_deg:
        raise UserError(
            f"calibration refused: the board turned about one axis only (the axes of its turns between "
            f"poses are at most {spread:.1f} deg apart, calibration.min_rotation_spread_deg = "
            f"{cfg.min_rotation_spread_deg}): the camera's position along it is not fixed. Use poses that "
            "tilt the board both ways (the generated poses do); nothing written"
        )


def check_prior(sol: Solution, T_prior: FloatArray, cfg: CalibrationConfig) -> None:
    """Refuse a solution far from the camera pose the config gave roughly (by eye, or an earlier
    calibration): a wrong board size, a board seen mirrored or a bad hand pose put it there, and
    a camera placed metres off would pass every later check."""
    d = float(np.linalg.norm(sol.T_world_camera[:3, 3] - T_prior[:3, 3]))
    a = angle_deg(T_prior[:3, :3].T @ sol.T_world_camera[:3, :3])
    if not (d <= cfg.max_prior_offset_m and a <= cfg.max_prior_angle_deg):
        raise UserError(
            f"calibration refused: the solution puts the camera {100 * d:.1f} cm and {a:.1f} deg from the pose "
            f"configured (hardware.realsense position/quat_xyzw or the earlier extrinsics file; limits "
            f"calibration.max_prior_offset_m = {cfg.max_prior_offset_m}, max_prior_angle_deg = "
            f"{cfg.max_prior_angle_deg}): check the board's square size and mounting, or correct the rough "
            "pose; nothing written"
        )


def check(sol: Solution | None, detected: int, shown: int, cfg: CalibrationConfig) -> None:
    """Refuse, with the numbers, a calibration that is not good enough to be written."""
    if detected < cfg.min_poses or sol is None:
        raise UserError(
            f"calibration refused: the board was detected at {detected} of {shown} poses "
            f"(calibration.min_poses = {cfg.min_poses}); nothing written"
        )
    problems = residual_problems(sol, cfg)
    if problems:
        per_pose = ", ".join(
            f"{px:.2f} px/{al:+.1f} mm along/{ac:.1f} mm across at {z:.2f} m"
            for px, al, ac, z in zip_longest(
                sol.residual_px, sol.along_mm, sol.across_mm, sol.distance_m, fillvalue=nan
            )
        )
        raise UserError(
            "calibration refused: " + "; ".join(problems) + " (the solution's board vs each view's own PnP "
            f"board, at the centre of its detected corners; per pose: {per_pose}); nothing written"
        )


def residual_problems(sol: Solution, cfg: CalibrationConfig) -> list[str]:
    """What is wrong with a solution's residuals (see the module's docstring), each naming its limit."""
    if not (np.all(np.isfinite(sol.T_world_camera)) and np.all(np.isfinite(sol.T_tcp_board))):
        return ["the solution is not finite"]
    px, across = np.asarray(sol.residual_px, float), np.asarray(sol.across_mm, float)
    z, along = np.asarray(sol.distance_m, float), np.asarray(sol.along_mm, float)
    values = np.concatenate([px, across, along, z])
    if px.size == 0 or not (across.size == along.size == z.size == px.size) or not np.all(np.isfinite(values)):
        return [f"a residual is missing or not finite (px {sol.residual_px}, mm {sol.along_mm} / {sol.across_mm})"]
    out = []
    if px.max() > cfg.max_reprojection_px:
        limit = f"calibration.max_reprojection_px = {cfg.max_reprojection_px}"
        out.append(f"largest reprojection residual {px.max():.2f} px > {limit}")
    if across.max() > cfg.max_residual_mm:
        i = int(across.argmax())
        limit = f"calibration.max_residual_mm = {cfg.max_residual_mm}"
        out.append(f"pose {i}'s board {across[i]:.1f} mm off across the line of sight > {limit}")
    return out + _depth_problems(along, z, cfg.max_depth_residual_mm_at_1m)


def _depth_problems(along: FloatArray, z: FloatArray, at_1m: float) -> list[str]:
    """The along-sight residuals against a limit growing with z^2 (a view's depth error does), one by
    one and their mean (each view's error is its own; a systematic one is every view's)."""
    depth, field = along / z**2, f"calibration.max_depth_residual_mm_at_1m = {at_1m}"
    out = []
    i = int(np.abs(depth).argmax())
    if abs(depth[i]) > at_1m:
        where = f"pose {i}'s board {along[i]:+.1f} mm off along the line of sight, {z[i]:.2f} m away"
        out.append(f"{where} > {at_1m * z[i] ** 2:.1f} mm ({field} x distance^2)")
    n, mean = depth.size, float(depth.mean())
    if abs(mean) > at_1m / np.sqrt(n):
        what = f"every view off the same way along its line of sight: mean {mean:+.1f} mm at 1 m over {n} poses"
        why = "a camera off along its axis, or a wrong calibration.square_length"
        out.append(f"{what} > {at_1m / np.sqrt(n):.1f} mm ({field} / sqrt({n}); {why})")
    return out


def write_calibration(path: Path, sol: Solution, poses: list[dict[str, Any]], camera: str, board: str) -> None:
    """The file the camera backend reads (``hardware.realsense.extrinsics_file``), atomically."""
    data = {
        "T_world_camera": np.round(sol.T_world_camera, 9).tolist(),
        "T_tcp_board": np.round(sol.T_tcp_board, 9).tolist(),
        "camera": camera,
        "board": board,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "residual_px": {"max": max(sol.residual_px), "mean": float(np.mean(sol.residual_px))},
        "residual_mm": {"max": max(sol.residual_mm), "mean": float(np.mean(sol.residual_mm))},
        "poses": poses,
    }
    write_text_atomic(path, json.dumps(data, indent=2) + "\n")
