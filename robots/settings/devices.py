"""Settings of the cell's devices and fixed parts: robot placement and limits, gripper, camera(s),
table/bin geometry and work area, and the simulator's physics."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator

from robots.settings.base import Section

Vec3 = tuple[float, float, float]
# m, world frame: a cell's parts lie within 100 m of its origin. Unbounded, a table top at -4.5e15 m
# made the work-area crop's 5 cm and 40 cm margins round away, refused naming the crop, not the field
WorldCoord = Annotated[float, Field(ge=-100.0, le=100.0)]
WorldVec3 = tuple[WorldCoord, WorldCoord, WorldCoord]
JointAccel = Annotated[float, Field(gt=0.0, le=40.0)]  # rad/s^2; no UR joint accelerates faster
JointAngle = Annotated[float, Field(ge=-2 * math.pi, le=2 * math.pi)]


class RobotConfig(Section):
    model: Literal["ur5", "ur5e"] = Field(
        "ur5", description="the arm the planner and the simulator model (robots.description: a UR5 CB3 or a UR5e)"
    )
    base_position: WorldVec3 = (0.0, 0.0, 0.0)
    base_yaw: float = Field(0.0, ge=-2 * math.pi, le=2 * math.pi, description="rad about world z")
    pedestal_height: float = Field(0.0, ge=0.0, le=3.0, description="extra height of the robot pedestal (m)")
    home: tuple[JointAngle, JointAngle, JointAngle, JointAngle, JointAngle, JointAngle] = Field(
        default=(0.525, -1.744, 1.604, -1.431, -1.571, 0.0),
        description="rad; TCP about (0.30, 0.30, 0.35) pointing down, beside the camera's view",
    )
    acceleration_limits: tuple[JointAccel, JointAccel, JointAccel, JointAccel, JointAccel, JointAccel] = Field(
        default=(5.0, 5.0, 5.0, 8.0, 8.0, 8.0), description="rad/s^2; chosen, the URDF has none"
    )
    velocity_scale: float = Field(0.5, gt=0.0, le=1.0, description="fraction of the URDF velocity limits used")


class GripperConfig(Section):
    model: Literal["robotiq_2f_85"] = "robotiq_2f_85"
    close_speed: float = Field(0.1, gt=0.0, le=0.15, description="m/s")
    close_force: float = Field(
        30.0, gt=0.0, le=235.0, description="N, grip force per jaw (sim: 30 N -> 3 N m driver, what held in picks)"
    )
    pad_friction: float = Field(1.5, gt=0.0, le=10.0)


# Depth-sensor presets: Kinect v2 depth 512 x 424, 70.6 x 60 deg, 0.5-4.5 m; the RealSense D435
# defaults below are its 640 x 480 stream with a 42.5 deg vertical field of view.
CAMERA_PRESETS: dict[str, dict[str, Any]] = {
    "kinect_v2": {"width": 512, "height": 424, "fov_y_deg": 60.0, "near": 0.5, "far": 4.5},
    "realsense_d435": {},
}


class CameraConfig(Section):
    name: str = "main"
    model: Literal["kinect_v2", "realsense_d435"] = "realsense_d435"
    width: int = Field(640, ge=16, le=4096)
    height: int = Field(480, ge=16, le=4096)
    fov_y_deg: float = Field(42.5, gt=1.0, lt=170.0)
    near: float = Field(0.1, gt=0.0, le=20.0)
    far: float = Field(3.0, gt=0.0, le=50.0)
    eye: Vec3 = (0.95, 0.0, 0.75)
    target: Vec3 = (0.5, 0.0, 0.0)
    depth_noise: bool = False
    depth_noise_std: float = Field(0.001, ge=0.0, le=0.1, description="m, per-pixel Gaussian at 1 m, grows with z^2")
    depth_quantisation: float = Field(0.001, ge=0.0, le=0.1, description="m, depth step; 0 disables")
    noise_seed: int = Field(0, ge=0, description="seed of the depth-noise stream (each capture draws the next)")

    @model_validator(mode="before")
    @classmethod
    def _model_preset(cls, data: Any) -> Any:
        """``model`` presets the sensor's size, field of view and range; explicit fields win."""
        if isinstance(data, dict) and data.get("model") in CAMERA_PRESETS:
            return {**CAMERA_PRESETS[data["model"]], **data}
        return data

    @model_validator(mode="after")
    def _looks_somewhere(self) -> CameraConfig:
        if math.dist(self.eye, self.target) < 1e-6:
            raise ValueError(f"eye {list(self.eye)} and target {list(self.target)} coincide: the camera looks nowhere")
        return self

    @field_validator("far")
    @classmethod
    def _far_after_near(cls, v: float, info):  # type: ignore[no-untyped-def]
        near = info.data.get("near", 0.0)
        if v <= near:
            raise ValueError(f"far ({v}) must be greater than near ({near})")
        return v


class WorldConfig(Section):
    """The cell's fixed parts: table, floor, robot pedestal, drop-off bin and the work area where
    objects are presented. The one description of them: the simulator builds its world from it, the
    planner plans against it and perception crops to the work area (on a real cell, measure them and
    set this section)."""

    table_top_z: WorldCoord = Field(0.0, description="m, world; the table surface the robot and objects stand on")
    table_extent: tuple[WorldCoord, WorldCoord, WorldCoord, WorldCoord] = Field(
        (0.15, 1.05, -0.6, 0.6), description="m, world; xmin, xmax, ymin, ymax of the table top (robot side first)"
    )
    floor_depth: float = Field(0.72, gt=0.0, le=5.0, description="m; the floor lies this far below the table top")
    pedestal_size: float = Field(0.2, ge=0.0, le=2.0, description="m; square pedestal under the robot base (0: none)")
    bin_center: WorldVec3 = Field(
        (0.32, -0.42, 0.0), description="m, world; centre of the bin's floor (underside), on the table within reach"
    )
    # 30 cm: its 28 cm inside holds the longest shipped objects (the hammer 333 mm, the chain 310 mm)
    # on its 40 cm diagonal; they could not lie in a 22 cm bin and tipped out over its walls
    bin_size: Vec3 = Field((0.30, 0.30, 0.10), description="m; outer size of the bin (x, y, height)")
    bin_wall: float = Field(0.01, gt=0.0, le=0.2, description="m; thickness of the bin's floor and walls")
    work_area_center: tuple[WorldCoord, WorldCoord] = Field(
        (0.5, 0.0), description="m, world; centre of the square on the table where objects are presented"
    )
    work_area_size: float = Field(0.30, gt=0.05, le=1.0, description="m; side of that square")

    @field_validator("table_extent")
    @classmethod
    def _extent_ordered(cls, v: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        if not (v[0] < v[1] and v[2] < v[3]):
            raise ValueError(f"table_extent {v} must be (xmin, xmax, ymin, ymax) with min < max")
        return v

    @field_validator("bin_size")
    @classmethod
    def _bin_positive(cls, v: Vec3) -> Vec3:
        if min(v) <= 0:
            raise ValueError(f"bin_size {v} must be positive")
        return v

    @model_validator(mode="after")
    def _bin_not_inside_the_table(self) -> WorldConfig:
        """A bin over the table stands on it or higher: a table top moved alone left it inside the
        table, its drop pose 5 cm above the table, its releases on the table top."""
        (bx, by, bz), (sx, sy, _) = self.bin_center, self.bin_size
        x0, x1, y0, y1 = self.table_extent
        over = bx + sx / 2 > x0 and bx - sx / 2 < x1 and by + sy / 2 > y0 and by - sy / 2 < y1
        if over and bz < self.table_top_z - 0.005:
            raise ValueError(
                f"bin_center {self.bin_center} stands over the table_extent {self.table_extent} with its floor "
                f"{self.table_top_z - bz:.3f} m below table_top_z = {self.table_top_z}: set its z to the table top "
                "(or the stand it is on)"
            )
        return self

    @model_validator(mode="after")
    def _work_area_on_the_table(self) -> WorldConfig:
        """Objects are presented in the work area: off the table they fall to the floor."""
        (cx, cy), h = self.work_area_center, self.work_area_size / 2
        x0, x1, y0, y1 = self.table_extent
        if not (x0 <= cx - h and cx + h <= x1 and y0 <= cy - h and cy + h <= y1):
            raise ValueError(
                f"work_area_center {self.work_area_center} with work_area_size {self.work_area_size} reaches "
                f"off the table_extent {self.table_extent}"
            )
        return self


class SimConfig(Section):
    gui: bool = False
    renderer: Literal["tiny", "egl", "auto"] = "tiny"
    time_step: float = Field(1.0 / 240.0, gt=0.0, le=0.02)
    solver_iterations: int = Field(150, ge=10, le=10000)
    settle_time: float = Field(1.5, ge=0.0, le=60.0, description="s of sim time to let a scene settle")
    settle_max_time: float = Field(
        5.0, ge=0.0, le=60.0, description="s; then on until no object moves (5 mm/s, 0.05 rad/s), at most this"
    )
    contact_force_limit: float = Field(
        30.0, gt=0.0, le=500.0, description="N; robot contact with the table/bin/other objects above this stops the arm"
    )
    min_object_mass: float = Field(
        0.005,
        ge=0.0,
        le=1.0,
        description="kg; a lighter object (not a static one, mass 0) is given this much: PyBullet pushes a "
        "1 g body out of a 30 N pinch. 0 keeps every mass",
    )
    object_collision: Literal["auto", "urdf", "vhacd"] = Field(
        "auto",
        description="what objects collide with: their URDF's shapes, or V-HACD pieces of their visual mesh "
        "(keeps a cup's cavity, which the YCB models' four packaged pieces fill; robots/sim/decompose.py); "
        "auto: V-HACD for objects from an objects folder (--objects-dir), the URDF's for the procedural "
        "set (already decomposed) and the primitives",
    )
    vhacd_resolution: int = Field(200_000, ge=10_000, le=16_000_000, description="V-HACD voxels per mesh")
    collision_cache: str = Field(
        "", description="folder for the V-HACD pieces, reused across runs ('': one temporary folder per process)"
    )
    gripper_torque_per_newton: float = Field(
        0.1,
        gt=0.0,
        le=10.0,
        description="N m of finger_joint torque per N of grip; measured: 3 N m gives 26-31 N per pad",
    )
