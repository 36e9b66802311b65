"""A user's own cloud or depth image, read and put in the world frame in metres.

Files (``cell detect --cloud`` / ``--depth``):

* ``.ply`` / ``.pcd`` (read by open3d; colours kept), ``.npz`` with ``points`` (N x 3) and
  optionally ``colors`` (N x 3, 0-1 or 0-255).
* ``depth.png``: a 16-bit (or 8-bit) single-channel image of depth *units* along the optical axis,
  0 for no return, with ``K.json``: ``{"fx", "fy", "cx", "cy", "width", "height"}`` and optionally
  ``"depth_scale"`` (metres per unit; default 0.001, i.e. millimetres, as RealSense and most
  RGB-D drivers write). A ``.npy`` depth image holds float metres.
* ``T.json``: the camera's pose in the world, ``{"T_world_camera": [[...4 x 4...]]}`` (translation
  in metres), or a bare 4 x 4 list.

Frames: ``world`` = z up, the table horizontal; ``camera`` = the optical frame (x right, y down,
z forward: OpenCV, RealSense, ROS ``*_optical_frame``), mapped to the world by ``T_world_camera``.
Units of points: ``m`` (default), ``cm`` or ``mm``, converted to metres before the extrinsic is
applied; the world points are then rounded to 10 nm. A cloud given as metres that spans more
than ``MAX_EXTENT_M`` is refused: it is almost certainly in millimetres (a table-top scene spans
under 3 m, a depth camera sees under 10 m).
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cell.errors import UserError

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
FRAMES = ("world", "camera")
MAX_EXTENT_M = 10.0
MIN_EXTENT_M = 0.01  # a scene of objects on a table spans more than a centimetre
GRID_DECIMALS = 8  # world points are rounded to 1e-8 m
DEFAULT_DEPTH_SCALE = 0.001


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    depth_scale: float = DEFAULT_DEPTH_SCALE


def unit_scale(units: str) -> float:
    if units not in UNITS:
        raise UserError(f"units {units!r}: expected one of {', '.join(UNITS)}")
    return UNITS[units]


def check_extent(points: np.ndarray, units: str, source: str = "the cloud") -> None:
    """Refuse a cloud in metres that is too large to be one (the likely millimetres), and one said to
    be in mm or cm that comes to under a centimetre (the likely metres), each said so."""
    if len(points) < 2:
        return
    lo, hi = np.percentile(points, [1, 99], axis=0)
    extent = float(np.max(hi - lo))
    if units != "m":
        metres = extent * unit_scale(units)
        if 0.0 < metres < MIN_EXTENT_M:
            raise UserError(
                f"{source} spans {extent:.3g} units read as {units}, {metres * 1000:.2g} mm: it looks like metres."
                " Drop --units (Python: units='m'); nothing is converted silently"
            )
        return
    if extent > MAX_EXTENT_M:
        raise UserError(
            f"{source} spans {extent:.0f} units but is read as metres (more than {MAX_EXTENT_M:.0f} m): it looks "
            "like millimetres. Say so with --units mm (Python: units='mm'); nothing is converted silently"
        )


def as_points(points: Any, source: str = "the cloud") -> np.ndarray:
    """N x 3 float points from what a user passes; real numbers only (complex, text, objects and
    booleans are refused, not cast)."""
    arr = np.asarray(points)
    if arr.dtype.kind not in "iuf":
        raise UserError(f"{source}: points must be real numbers, got dtype {arr.dtype}")
    pts = arr.astype(float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise UserError(f"{source}: points must be N x 3, got shape {pts.shape}")
    return pts


def to_world(
    points: np.ndarray, frame: str, units: str, T_world_camera: np.ndarray | None, source: str = "the cloud"
) -> np.ndarray:
    """N x 3 points in the world frame, metres."""
    pts = as_points(points, source)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    check_extent(pts, units, source)
    pts = pts * unit_scale(units)
    if frame not in FRAMES:
        raise UserError(f"frame {frame!r}: expected world (z up) or camera (optical: x right, y down, z forward)")
    if frame == "camera":
        if T_world_camera is None:
            raise UserError(f"{source} is in the camera frame: give the camera's pose (--extrinsics T.json)")
        T = check_pose(T_world_camera, "T_world_camera")
        pts = pts @ T[:3, :3].T + T[:3, 3]
    # on a 10 nm grid (far finer than any sensor): a cloud converted between frames and units
    # then gives the same grasps, not ones that differ where rounding moved a point across a voxel
    return np.round(pts, GRID_DECIMALS)


def check_pose(T: Any, name: str) -> np.ndarray:
    try:
        M = np.asarray(T, dtype=float)
    except (TypeError, ValueError):
        raise UserError(f"{name} must be a finite 4 x 4 matrix of numbers, got {T!r:.80}") from None
    if M.shape != (4, 4):
        raise UserError(f"{name} must be a finite 4 x 4 matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        (r, c), *_ = np.argwhere(~np.isfinite(M))
        raise UserError(f"{name} must be a finite 4 x 4 matrix: entry [{r}][{c}] is {M[r, c]}")
    if np.linalg.norm(M[:3, 3]) > MAX_EXTENT_M:
        raise UserError(
            f"{name}: translation {np.linalg.norm(M[:3, 3]):.0f} m from the origin (more than {MAX_EXTENT_M:.0f} m): "
            "it looks like millimetres; a pose's translation is in metres"
        )
    R = M[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or abs(np.linalg.det(R) - 1.0) > 1e-4:
        raise UserError(f"{name}: its 3 x 3 part is not a rotation (R R^T != I or det != 1)")
    if not np.allclose(M[3], [0, 0, 0, 1]):
        raise UserError(f"{name}: last row must be 0 0 0 1, got {M[3].tolist()}")
    return M


def _json(path: Path) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"{path} does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{path} is not valid JSON: {exc}") from None


def read_extrinsics(path: Path) -> np.ndarray:
    data = _json(path)
    T = data.get("T_world_camera") if isinstance(data, dict) else data
    if T is None:
        raise UserError(f"{path}: expected a 4 x 4 list or {{'T_world_camera': [[...]]}}")
    return check_pose(T, f"{path}: T_world_camera")


def read_intrinsics(path: Path) -> Intrinsics:
    data = _json(path)
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected an object with fx, fy, cx, cy, width, height")
    missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in data]
    if missing:
        raise UserError(f"{path}: missing {', '.join(missing)}")
    values: dict[str, Any] = {}
    for f in ("fx", "fy", "cx", "cy", "width", "height", "depth_scale"):
        v = data.get(f, DEFAULT_DEPTH_SCALE) if f == "depth_scale" else data[f]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise UserError(f"{path}: {f} must be a finite number, got {v!r}")
        if f in ("width", "height") and v != int(v):
            raise UserError(f"{path}: {f} must be a whole number of pixels, got {v!r}")
        values[f] = int(v) if f in ("width", "height") else float(v)
    k = Intrinsics(**values)
    if min(k.fx, k.fy, k.depth_scale) <= 0 or min(k.width, k.height) <= 0:
        raise UserError(f"{path}: fx, fy, width, height and depth_scale must be positive")
    return k


def read_cloud(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """(points, colours in 0-1 or None) as stored in the file, in its own frame and units."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"cloud {p} is a folder, not a file" if p.is_dir() else f"cloud {p} does not exist")
    suffix = p.suffix.lower()
    if suffix == ".npz":
        try:
            with np.load(p, allow_pickle=False) as z:
                if "points" not in z:
                    raise UserError(f"{p}: an .npz cloud needs a 'points' array (N x 3); it has {list(z.keys())}")
                pts = as_points(z["points"], str(p))
                colors = np.asarray(z["colors"], dtype=float) if "colors" in z else None
        except UserError:
            raise
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # truncated, not a zip, pickled
            raise UserError(f"{p}: not a readable .npz cloud ({type(exc).__name__}: {exc})") from None
        if colors is not None and colors.max(initial=0.0) > 1.0:
            colors = colors / 255.0
        return pts, colors
    if suffix in (".ply", ".pcd"):
        import open3d as o3d

        pcd = o3d.io.read_point_cloud(str(p))
        if not pcd.has_points():
            raise UserError(f"{p}: open3d read no points (not a point cloud, or empty)")
        short = _ply_shortfall(p) if suffix == ".ply" else None
        if short is not None:
            raise UserError(f"{p}: {short} (truncated?)")
        return np.asarray(pcd.points).copy(), (np.asarray(pcd.colors).copy() if pcd.has_colors() else None)
    raise UserError(f"cloud {p}: expected .ply, .pcd or .npz")


PLY_SIZES = {b"char": 1, b"int8": 1, b"uchar": 1, b"uint8": 1, b"short": 2, b"int16": 2, b"ushort": 2,
             b"uint16": 2, b"int": 4, b"int32": 4, b"uint": 4, b"uint32": 4, b"float": 4, b"float32": 4,
             b"double": 8, b"float64": 8}  # fmt: skip


def _ply_shortfall(p: Path) -> str | None:
    """Why a PLY file holds less than its header declares (open3d reads a cut file, fills the rest
    with zeros and only warns), or None. Rows with list properties are not sized (a line each in
    ASCII)."""
    data = p.read_bytes()
    end = data.find(b"end_header")
    if end < 0:
        return None
    body = data[data.index(b"\n", end) + 1 :] if b"\n" in data[end:] else b""
    fmt, rows, row_bytes, sized = b"", 0, 0, True
    for line in data[:end].splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0] == b"format":
            fmt = parts[1]
        elif len(parts) == 3 and parts[0] == b"element" and parts[2].isdigit():
            rows += int(parts[2])
            count = int(parts[2])
        elif len(parts) == 3 and parts[0] == b"property" and parts[1] in PLY_SIZES:
            row_bytes += count * PLY_SIZES[parts[1]]
        elif parts[:2] == [b"property", b"list"]:
            sized = False
    if fmt == b"ascii":
        lines = sum(1 for ln in body.splitlines() if ln.strip())
        return None if lines >= rows else f"its header declares {rows} rows, the file has {lines}"
    if sized and len(body) < row_bytes:
        return f"its header declares {row_bytes} bytes of data, the file has {len(body)}"
    return None


def read_depth(path: Path, k: Intrinsics) -> np.ndarray:
    """Depth in metres (H x W, 0 for no return) from a PNG of depth units or an .npy."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"depth image {p} is a folder, not a file" if p.is_dir() else f"depth image {p} does not exist")
    try:
        if p.suffix.lower() == ".npy":
            arr, scale = np.load(p, allow_pickle=False), 1.0  # float metres
        else:
            from PIL import Image

            with Image.open(p) as im:
                arr = np.asarray(im)
            scale = k.depth_scale
    except (OSError, ValueError, EOFError) as exc:  # truncated, not an image, pickled (PIL's errors are OSErrors)
        raise UserError(f"depth image {p}: not readable ({type(exc).__name__}: {exc})") from None
    if arr.dtype.kind not in "iuf":
        raise UserError(f"depth image {p}: expected numbers, got dtype {arr.dtype}")
    raw = arr.astype(float)
    if raw.ndim != 2:
        raise UserError(f"depth image {p}: expected one channel, got shape {raw.shape}")
    if raw.shape != (k.height, k.width):
        raise UserError(f"depth image {p} is {raw.shape[1]}x{raw.shape[0]} but the intrinsics say {k.width}x{k.height}")
    return raw * scale


def depth_points(depth_m: np.ndarray, k: Intrinsics) -> np.ndarray:
    """Camera-frame points (metres) of every valid pixel."""
    from cell.perception.backproject import depth_to_camera_points

    pts, _ = depth_to_camera_points(depth_m, k.fx, k.fy, k.cx, k.cy)
    return pts


@dataclass(frozen=True)
class CloudInput:
    """A user's points as read from files, with the frame and units they are in."""

    points: np.ndarray
    colors: np.ndarray | None
    frame: str
    units: str
    T_world_camera: np.ndarray | None
    source: Path


def load_input(
    cloud: Path | None,
    depth: Path | None,
    intrinsics: Path | None,
    extrinsics: Path | None,
    frame: str | None,
    units: str,
) -> CloudInput:
    """``cell detect --cloud`` / ``--depth`` files -> points. A depth image is in the camera frame
    (its unit is K.json's ``depth_scale``); a cloud is in ``frame`` (default: camera when an
    extrinsic is given, else world) and ``units``."""
    if (cloud is None) == (depth is None):
        raise UserError("give one of --cloud FILE or --depth FILE")
    T = None if extrinsics is None else read_extrinsics(extrinsics)
    if depth is not None:
        if intrinsics is None:
            raise UserError("--depth needs --intrinsics K.json (fx, fy, cx, cy, width, height[, depth_scale])")
        if frame not in (None, "camera") or units != "m":
            raise UserError("--depth is in the camera frame, in K.json's depth_scale: drop --frame/--units")
        k = read_intrinsics(intrinsics)
        pts = depth_points(read_depth(depth, k), k)
        if len(pts) and float(np.percentile(pts[:, 2], 99)) > MAX_EXTENT_M:  # --units does not apply here
            raise UserError(
                f"depth image {depth}: depths up to {np.percentile(pts[:, 2], 99):.0f} m with depth_scale "
                f"{k.depth_scale} ({intrinsics}): the scale is likely wrong (metres per depth unit, "
                "0.001 for a PNG in millimetres)"
            )
        return CloudInput(pts, None, "camera", "m", T, depth)
    pts, colors = read_cloud(cloud)  # type: ignore[arg-type]
    return CloudInput(pts, colors, frame or ("camera" if T is not None else "world"), units, T, cloud)  # type: ignore[arg-type]
