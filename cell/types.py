"""Shared data types of the cell: frames, clouds, grasps, trajectories, attempt records.

Every stage (perception, sampling, scoring, planning, execution, logging) passes these
around; nothing else should define its own variant of them. Arrays are float64 unless noted.
Poses are 4x4 homogeneous transforms ``T_parent_child`` (maps child coordinates to parent).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def pose_from_pos_quat(position: FloatArray | list[float], quat_xyzw: FloatArray | list[float]) -> FloatArray:
    """4x4 transform from a position and a unit quaternion (x, y, z, w)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.asarray(quat_xyzw, dtype=float)).as_matrix()
    T[:3, 3] = np.asarray(position, dtype=float)
    return T


def pos_quat_from_pose(T: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(position, quaternion x-y-z-w) of a 4x4 transform."""
    from scipy.spatial.transform import Rotation

    return np.asarray(T[:3, 3], dtype=float).copy(), Rotation.from_matrix(T[:3, :3]).as_quat()


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole model; pixel (u, v) = (fx * x / z + cx, fy * y / z + cy) in the optical frame
    (x right, y down, z forward)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> FloatArray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass
class CameraFrame:
    """One RGB-D capture. ``depth`` is metric (metres, float32); 0 or NaN marks no return.
    ``T_world_camera`` is the pose of the optical frame (z forward, x right, y down)."""

    rgb: NDArray[np.uint8]  # H x W x 3
    depth: NDArray[np.float32]  # H x W, metres
    intrinsics: CameraIntrinsics
    T_world_camera: FloatArray
    timestamp: float  # on the backend's clock (sim time in simulation)
    camera_name: str = "main"


@dataclass
class PointCloud:
    """An N x 3 cloud in the world frame with optional per-point normals and colours."""

    points: FloatArray
    normals: FloatArray | None = None
    colors: FloatArray | None = None  # N x 3 in [0, 1]
    viewpoints: FloatArray | None = None  # camera origin(s) the points were seen from, M x 3

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def select(self, mask: NDArray[np.bool_] | NDArray[np.int64]) -> PointCloud:
        return PointCloud(
            points=self.points[mask],
            normals=None if self.normals is None else self.normals[mask],
            colors=None if self.colors is None else self.colors[mask],
            viewpoints=self.viewpoints,
        )


@dataclass(frozen=True)
class PlaneModel:
    """Plane n . p + d = 0 with unit normal ``n`` pointing away from the support (up)."""

    normal: FloatArray
    d: float

    def signed_distance(self, points: FloatArray) -> FloatArray:
        return points @ self.normal + self.d


@dataclass
class Grasp:
    """A parallel-jaw grasp in the paper's hand frame: x = approach, y = closing direction,
    z = x cross y, origin at the bottom centre of the hand (between the finger roots).

    ``T_world_grasp`` is that frame in the world. ``width`` is the jaw opening (m) the grasp
    expects to close from."""

    T_world_grasp: FloatArray
    width: float
    score: float | None = None
    points_in_hand: FloatArray | None = None  # K x 3, in the grasp frame (the scoring crop)
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def approach(self) -> FloatArray:
        return self.T_world_grasp[:3, 0]

    @property
    def closing(self) -> FloatArray:
        return self.T_world_grasp[:3, 1]

    @property
    def position(self) -> FloatArray:
        return self.T_world_grasp[:3, 3]


@dataclass
class JointTrajectory:
    """A time-parameterised joint trajectory sampled at a fixed control rate.

    ``times`` (T,) start at 0 and increase; positions/velocities/accelerations are T x n."""

    times: FloatArray
    positions: FloatArray
    velocities: FloatArray
    accelerations: FloatArray | None = None
    joint_names: tuple[str, ...] = ()

    @property
    def duration(self) -> float:
        return float(self.times[-1]) if len(self.times) else 0.0

    def __len__(self) -> int:
        return int(self.times.shape[0])


@dataclass(frozen=True)
class ExecutionResult:
    """What executing a trajectory on an arm gave."""

    completed: bool
    max_tracking_error: float  # rad, max over joints and samples
    final_positions: FloatArray
    duration: float  # on the backend's clock
    stop_reason: str | None = None  # set when the motion was stopped early (contact, safety)


@dataclass(frozen=True)
class GripperResult:
    """Outcome of a gripper command: final jaw width (m) and the gripper's own object detection."""

    width: float
    object_detected: bool


@dataclass
class AttemptRecord:
    """One grasp attempt as written to ``attempts.jsonl``. Fields filled stage by stage."""

    round_index: int
    attempt_index: int
    scene_seed: int
    grasp: dict[str, Any] | None = None  # position, quaternion, width, score
    planning_outcome: str | None = None
    verify_outcome: str | None = None
    ground_truth_success: bool | None = None
    timings: dict[str, float] = field(default_factory=dict)
    transitions: list[dict[str, Any]] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
