"""Config of the real cell: UR arm over RTDE, Robotiq 2F-85 over its URCap socket, RealSense camera.

Used only by the hardware backend (``backend = "ur_robotiq"``); the simulator ignores it. Every
limit here is checked by the driver before anything is sent to the robot (see docs/backends.md).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, model_validator

from robots.settings.base import Section

_TWO_PI = 2.0 * math.pi
# bounds that no UR reaches, so that a typo (or 1e9) is refused rather than obeyed
JointAngle = Annotated[float, Field(ge=-_TWO_PI, le=_TWO_PI)]
JointSpeed = Annotated[float, Field(gt=0.0, le=_TWO_PI)]  # rad/s; the fastest UR joints turn 360 deg/s
Coordinate = Annotated[float, Field(ge=-2.0, le=2.0)]  # m in the robot base frame (UR reach <= 1.3 m)
Vec3 = tuple[Coordinate, Coordinate, Coordinate]
Joint6 = tuple[JointAngle, JointAngle, JointAngle, JointAngle, JointAngle, JointAngle]
Speed6 = tuple[JointSpeed, JointSpeed, JointSpeed, JointSpeed, JointSpeed, JointSpeed]


class URConfig(Section):
    host: str = Field("192.168.1.10", description="IP address of the UR controller")
    model: Literal["ur5", "ur5e"] = Field("ur5e", description="selects the nominal DH kinematics")
    control_rate_hz: float = Field(500.0, ge=10.0, le=1000.0, description="servoJ rate: 500 e-Series, 125 CB3")
    servo_lookahead_s: float = Field(0.1, ge=0.03, le=0.2, description="servoJ lookahead_time (0.03-0.2 s)")
    servo_gain: float = Field(300.0, ge=100.0, le=2000.0, description="servoJ gain (100-2000)")
    servo_stop_deceleration: float = Field(10.0, gt=0.0, le=40.0, description="rad/s^2 for servoStop")
    stop_deceleration: float = Field(2.0, gt=0.0, le=40.0, description="rad/s^2 for stopJ")
    watchdog_timeout_s: float = Field(
        0.05, gt=0.0, le=1.0, description="client watchdog: stop the arm when no command went out for this long"
    )
    robot_watchdog_min_hz: float = Field(
        10.0, gt=0.0, le=500.0, description="controller-side watchdog (setWatchdog): the robot stops below this rate"
    )
    connect_attempts: int = Field(3, ge=1, le=20)
    reconnect_wait_s: float = Field(0.5, ge=0.0, le=10.0)
    lower_limits: Joint6 = (-_TWO_PI, -_TWO_PI, -math.pi, -_TWO_PI, -_TWO_PI, -_TWO_PI)
    upper_limits: Joint6 = (_TWO_PI, _TWO_PI, math.pi, _TWO_PI, _TWO_PI, _TWO_PI)
    velocity_limits: Speed6 = Field(
        (math.pi,) * 6, description="rad/s before robot.velocity_scale (UR5/UR5e: 180 deg/s)"
    )
    workspace_min: Vec3 = Field(
        (-0.85, -0.85, 0.02), description="m, TCP and flange box in the robot base frame (as on the pendant)"
    )
    workspace_max: Vec3 = (0.85, 0.85, 1.0)
    tcp_offset: float = Field(0.1503, ge=0.0, le=0.5, description="m along the flange z to the TCP")
    tracking_lag_s: float = Field(
        0.12, ge=0.0, le=1.0, description="tracking error = distance to the commands of this last window"
    )
    max_tracking_error: float = Field(0.05, gt=0.0, le=0.5, description="rad")
    data_stale_s: float = Field(
        0.05,
        gt=0.0,
        le=1.0,
        description="s of servo periods (3 at least) the controller's RTDE timestamp may stay unchanged"
        " during a trajectory before its joints and force count as stale (a fault)",
    )
    start_tolerance: float = Field(0.02, gt=0.0, le=0.2, description="rad: trajectory start vs current position")
    unlock_wait_s: float = Field(
        5.0, ge=0.0, le=60.0, description="s after a protective stop before the unlock (a UR refuses sooner: 5 s)"
    )
    unlock_settle_s: float = Field(
        2.0,
        gt=0.0,
        le=30.0,
        description="s the safety mode may take to read NORMAL after the dashboard accepted the unlock"
        " (the controller's reply comes before its RTDE packages say so)",
    )
    speed_scaling: float = Field(
        1.0,
        gt=0.0,
        le=1.0,
        description="fraction of the arm's speed (and its square of the acceleration) planned"
        " for this cell, on top of robot.velocity_scale; the pendant's speed slider slows the stream further",
    )
    speed_pause_timeout_s: float = Field(
        30.0, gt=0.0, le=600.0, description="s a trajectory may stay paused (speed slider or scaling at 0)"
    )

    @model_validator(mode="after")
    def _ordered(self) -> URConfig:
        for name, lo, hi in (
            ("lower_limits/upper_limits", self.lower_limits, self.upper_limits),
            ("workspace_min/workspace_max", self.workspace_min, self.workspace_max),
        ):
            for i, (a, b) in enumerate(zip(lo, hi, strict=True)):
                if a >= b:
                    raise ValueError(f"{name}[{i}]: {a} is not below {b}")
        return self


class RobotiqConfig(Section):
    host: str = Field("192.168.1.10", description="the UR controller running the Robotiq URCap")
    port: int = Field(63352, ge=1, le=65535)
    reply_timeout_s: float = Field(1.0, gt=0.0, le=30.0, description="per command reply")
    activation_timeout_s: float = Field(5.0, gt=0.0, le=60.0)
    move_timeout_s: float = Field(5.0, gt=0.0, le=60.0)
    poll_interval_s: float = Field(0.01, gt=0.0, le=1.0)
    open_count: int = Field(0, ge=0, le=255, description="POS register value at the widest opening")
    closed_count: int = Field(227, ge=0, le=255, description="POS register value fully closed (calibrate)")
    open_width: float = Field(0.085, gt=0.0, le=0.2, description="m at open_count")
    closed_width: float = Field(0.0, ge=0.0, le=0.2, description="m at closed_count")
    min_speed: float = Field(0.02, gt=0.0, le=1.0, description="m/s at SPE 0")
    max_speed: float = Field(0.15, gt=0.0, le=1.0, description="m/s at SPE 255")
    min_force: float = Field(20.0, gt=0.0, le=500.0, description="N at FOR 0")
    max_force: float = Field(235.0, gt=0.0, le=500.0, description="N at FOR 255")

    @model_validator(mode="after")
    def _ordered(self) -> RobotiqConfig:
        if self.closed_count <= self.open_count:
            raise ValueError(f"closed_count ({self.closed_count}) must exceed open_count ({self.open_count})")
        if self.closed_width >= self.open_width:
            raise ValueError(f"closed_width ({self.closed_width}) must be below open_width ({self.open_width})")
        if self.min_speed >= self.max_speed or self.min_force >= self.max_force:
            raise ValueError("min_speed/min_force must be below max_speed/max_force")
        return self


class RealSenseConfig(Section):
    serial: str | None = Field(None, description="device serial; None takes the first one found")
    width: int = Field(640, ge=16, le=4096)
    height: int = Field(480, ge=16, le=4096)
    fps: int = Field(30, ge=1, le=300)
    min_depth: float = Field(0.1, gt=0.0, le=20.0)
    max_depth: float = Field(3.0, gt=0.0, le=20.0)
    warmup_frames: int = Field(15, ge=0, le=300, description="frames dropped at start (auto exposure)")
    frame_timeout_s: float = Field(2.0, gt=0.0, le=60.0)
    extrinsics_file: str | None = Field(
        None, description="JSON file with a 4x4 T_world_camera (hand-eye calibration); wins over the fields"
    )
    position: tuple[float, float, float] | None = Field(None, description="m, optical frame origin in the world")
    quat_xyzw: tuple[float, float, float, float] | None = Field(
        None, description="optical frame orientation in the world (z forward, x right, y down)"
    )

    @model_validator(mode="after")
    def _depth_range(self) -> RealSenseConfig:
        if self.min_depth >= self.max_depth:  # every pixel would be refused: each round 'no points'
            raise ValueError(f"min_depth ({self.min_depth}) must be below max_depth ({self.max_depth})")
        return self


class HardwareConfig(Section):
    camera: Literal["realsense", "none"] = Field(
        "realsense", description="'none' builds the cell without a camera (arm and gripper only)"
    )
    ur: URConfig = URConfig()
    robotiq: RobotiqConfig = RobotiqConfig()
    realsense: RealSenseConfig = RealSenseConfig()
    drivers: str | None = Field(
        None,
        pattern=r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$",
        description="module:function giving what the drivers connect to instead of the real devices "
        "(robots.hardware_backend.HardwareDrivers); 'robots.virtual:drivers' is the virtual cell",
    )
    confirmed_defaults: tuple[str, ...] = Field(
        (),
        description="fields a hardware run needs measured (robot.home, world.bin_center, hardware.ur.workspace_min/max,"
        " hardware.ur.speed_scaling) whose simulated-cell value is also this cell's: listed, that value is accepted",
    )
    shadow_print: bool = Field(True, description="shadow backend: print each command it would send (stderr)")
    shadow_log: str | None = Field(None, description="shadow backend: also append the commands to this JSONL file")
