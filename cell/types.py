"""Types of the algorithms and the supervisor: clouds, support planes, grasps, attempt records,
and the meshes an experiment draws into the recording (``SceneMesh``).

Device types (camera frames, trajectories, gripper and execution results, pose helpers) are the
device layer's, in ``robots.types``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robots.types import CameraFrame, FloatArray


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


@dataclass(frozen=True)
class DepthView:
    """What free-space reasoning needs of one capture: the metric depth image (0 or NaN: no
    return), the pinhole intrinsics and the optical frame's pose in the world."""

    depth: np.ndarray  # H x W, metres (z along the optical axis)
    fx: float
    fy: float
    cx: float
    cy: float
    T_world_camera: FloatArray

    @classmethod
    def of(cls, frame: CameraFrame) -> DepthView:
        k = frame.intrinsics
        return cls(
            np.asarray(frame.depth, dtype=np.float32), k.fx, k.fy, k.cx, k.cy, np.asarray(frame.T_world_camera, float)
        )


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


@dataclass(frozen=True)
class SceneMesh:
    """A triangle mesh in its body's frame (metres), to draw at the body's pose: an object or a
    fixture (the bin) of a simulated scene."""

    name: str
    vertices: FloatArray  # V x 3
    triangles: NDArray[np.int32]  # T x 3 vertex indices
    color: tuple[int, int, int]  # RGB 0-255


@dataclass
class AttemptRecord:
    """One grasp attempt as written to ``attempts.jsonl``. Fields filled stage by stage."""

    round_index: int
    attempt_index: int
    scene_seed: int
    grasp: dict[str, Any] | None = None  # position, quaternion, width, score
    planning_outcome: str | None = None
    verify_outcome: str | None = None
    verify_success: bool | None = None  # the supervisor's verdict (robot-side signals); False on any failure
    ground_truth_success: bool | None = None  # the simulator's label (experiments only; None on hardware)
    timings: dict[str, float] = field(default_factory=dict)
    transitions: list[dict[str, Any]] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)  # free-form diagnostics; nothing steers by them


def jsonable(value: Any) -> Any:
    """numpy scalars/arrays and tuples to plain JSON types (rows of the run folder and the recording);
    non-finite floats become None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
