"""Turning RealSense output into the project's CameraFrame pieces (no pyrealsense2 needed here)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robots.errors import HardwareError
from robots.settings.hardware import RealSenseConfig
from robots.types import CameraIntrinsics, FloatArray, pose_from_pos_quat


def depth_to_metres(
    raw: NDArray[np.uint16], depth_scale: float, min_depth: float, max_depth: float
) -> NDArray[np.float32]:
    """z16 depth units -> metres (float32); 0 (no return) and values outside the range become 0."""
    d = raw.astype(np.float32) * np.float32(depth_scale)
    d[(d < min_depth) | (d > max_depth)] = 0.0
    return d


def intrinsics_of(rs_intrinsics: Any) -> CameraIntrinsics:
    """From an ``rs.intrinsics`` (width, height, fx, fy, ppx, ppy) of the colour stream. The depth is
    aligned to colour, so both images share these; the colour lens distortion is left out
    (D400 colour streams report Brown-Conrady coefficients close to zero)."""
    return CameraIntrinsics(
        width=int(rs_intrinsics.width),
        height=int(rs_intrinsics.height),
        fx=float(rs_intrinsics.fx),
        fy=float(rs_intrinsics.fy),
        cx=float(rs_intrinsics.ppx),
        cy=float(rs_intrinsics.ppy),
    )


MAX_CAMERA_DISTANCE = 5.0  # m from the robot's base: farther is no arm's cell


def _matrix(data: object, where: str) -> FloatArray:
    """A 4x4 of JSON numbers (a number written as a string is not one: a hand-edited file)."""
    ok = isinstance(data, list) and all(
        isinstance(row, list) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in row)
        for row in data
    )
    try:
        T = np.asarray(data, dtype=float) if ok and len({len(r) for r in data}) <= 1 else np.zeros(0)  # type: ignore[union-attr, arg-type]
    except OverflowError:  # an integer of 400 digits is a JSON number, not a float
        T = np.zeros(0)
    if T.shape != (4, 4):
        raise HardwareError(
            f"{where}: expected a 4x4 matrix of numbers (or {{'T_world_camera': 4x4}}), got {str(data)[:120]}"
        )
    return T


def camera_pose(cfg: RealSenseConfig, base: FloatArray | None = None) -> FloatArray:
    """T_world_camera (optical frame) from ``extrinsics_file`` (JSON: a 4x4 list, or an object with
    key ``T_world_camera``) or else from ``position`` + ``quat_xyzw``; errors name the source. ``base``:
    the robot base's world position, which a plausible camera stands within 5 m of (None: the origin)."""
    if cfg.extrinsics_file is not None:
        p = Path(cfg.extrinsics_file)
        where = f"hardware.realsense.extrinsics_file {p}"
        if not p.is_file():
            raise HardwareError(f"{where} does not exist")
        try:
            data = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise HardwareError(f"{where} is not valid JSON: {exc}") from None
        if isinstance(data, dict):
            data = data.get("T_world_camera")
        T = _matrix(data, where)
    elif cfg.position is not None and cfg.quat_xyzw is not None:
        where = "hardware.realsense.position/quat_xyzw"
        q = np.asarray(cfg.quat_xyzw, dtype=float)
        if abs(np.linalg.norm(q) - 1.0) > 1e-3:
            raise HardwareError(f"{where}: quaternion {tuple(q)} is not unit length")
        T = pose_from_pos_quat(cfg.position, q)
    else:
        raise HardwareError(
            "the camera pose is unknown: set hardware.realsense.extrinsics_file (hand-eye calibration) "
            "or hardware.realsense.position and quat_xyzw"
        )
    if not np.all(np.isfinite(T)):
        raise HardwareError(f"{where}: not every entry is finite ({T.tolist()})")
    origin = np.zeros(3) if base is None else np.asarray(base, float)  # a lab's world origin may be a room corner
    far = float(np.linalg.norm(T[:3, 3] - origin))
    if not far <= MAX_CAMERA_DISTANCE:
        what = "the world origin" if base is None else f"the robot's base at {tuple(np.round(origin, 3).tolist())} m"
        raise HardwareError(
            f"{where}: the camera is {far:.1f} m from {what} "
            f"(more than {MAX_CAMERA_DISTANCE} m: millimetres written as metres?)"
        )
    R = T[:3, :3]
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-4) and np.linalg.det(R) > 0) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise HardwareError(f"{where}: not a rigid transform (rotation must be orthonormal, last row 0 0 0 1)")
    return T
