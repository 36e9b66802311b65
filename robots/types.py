"""Device types shared by the HAL, its backends and everything above: camera frames and intrinsics,
joint trajectories, execution and gripper results, and 4x4 pose helpers.

Arrays are float64 unless noted. Poses are 4x4 homogeneous transforms ``T_parent_child`` (maps child
coordinates to parent).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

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
class ContactGuard:
    """A guarded motion: stop at the first contact the arm feels above ``force`` (N).

    With a ``direction`` (where the motion goes) and a felt force vector, only the force *against*
    the motion is held to ``force``; across it (a finger pad sliding along an object's side) the
    motion stops above ``max_force`` (default: ``force``, i.e. any direction). A NaN always stops."""

    force: float  # N
    direction: tuple[float, float, float] | None = None  # world frame: where the motion goes (None: any)
    max_force: float | None = None  # N, any direction, when a direction is given (None: = force)

    def against_motion(self, vec: FloatArray) -> float:
        """The part (N) of the net force ``vec`` (world, on the tool) that pushes against the motion;
        the whole magnitude when there is no direction."""
        v = np.asarray(vec, dtype=float)
        if self.direction is None:
            return float(np.linalg.norm(v))
        d = np.asarray(self.direction, dtype=float)
        return -float(v @ d) / float(np.linalg.norm(d))

    def trips(self, felt: float, vec: FloatArray | None = None) -> bool:
        """Whether a felt force stops the motion: ``felt`` = the magnitude the arm feels (N), ``vec``
        = the net force vector on the tool (world, N) where the arm knows it."""
        if felt <= self.force:
            return False
        if self.direction is None or vec is None:
            return True  # NaN included: it never passed the comparison above
        limit = self.force if self.max_force is None else max(self.force, self.max_force)
        return not (self.against_motion(vec) <= self.force and felt <= limit)


@dataclass(frozen=True)
class ContactEvent:
    """Where a guarded motion stopped: at which sample, how far along, how hard, and on what."""

    sample: int  # index of the trajectory sample commanded when the contact was felt
    time: float  # s into the trajectory
    fraction: float  # of the trajectory's duration, 0..1
    force: float  # N, as the arm measured it
    where: str  # what touched what, as far as the arm can tell ("pad on something", a force direction)


@dataclass(frozen=True)
class ExecutionResult:
    """What executing a trajectory on an arm gave."""

    completed: bool
    max_tracking_error: float  # rad, max over joints and samples
    final_positions: FloatArray
    duration: float  # on the backend's clock
    stop_reason: str | None = None  # set when the motion was stopped early (contact, safety)
    contact: ContactEvent | None = None  # a guarded motion that stopped at a contact


@dataclass(frozen=True)
class GripperResult:
    """Outcome of a gripper command: final jaw width (m) and the gripper's own object detection."""

    width: float
    object_detected: bool


class SafetyState(enum.Enum):
    NORMAL = "normal"
    PROTECTIVE_STOP = "protective_stop"
    EMERGENCY_STOP = "emergency_stop"


@dataclass(frozen=True)
class ArmSpecs:
    joint_names: tuple[str, ...]
    lower_limits: FloatArray
    upper_limits: FloatArray
    velocity_limits: FloatArray  # rad/s
    acceleration_limits: FloatArray  # rad/s^2 (chosen by the project: URDFs carry none)
    control_rate_hz: float
    max_tracking_error: float = 0.05  # rad; beyond this execution stops with TrackingError
    feels_contact: bool = False  # offers execute_guarded (stops at a contact instead of faulting)
    unlock_wait_s: float | None = None  # a protective stop can be unlocked this long after it (None: cannot)

    @property
    def dof(self) -> int:
        return len(self.joint_names)


@dataclass(frozen=True)
class GripperSpecs:
    min_width: float  # m, fully closed
    max_width: float  # m, fully open (stroke)
    max_force: float  # N
    max_speed: float  # m/s
    finger_width: float = 0.022  # m, pad size along the approach axis (the full hand: cell.grasping.hand)


@dataclass(frozen=True)
class CameraSpecs:
    name: str
    intrinsics: CameraIntrinsics
    min_depth: float
    max_depth: float
    depth_noise_std: float = 0.0  # m at 1 m (0 when noise is off)
    extra: dict[str, float] = field(default_factory=dict)
