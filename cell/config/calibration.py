"""Config of ``cell calibrate``: the ChArUco board, the poses the arm shows it at, and when a
calibration is good enough to be written."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from robots.settings.base import Section

Vec3 = tuple[float, float, float]
Joint6 = tuple[float, float, float, float, float, float]


class CalibrationConfig(Section):
    dictionary: Literal["DICT_4X4_50", "DICT_5X5_100", "DICT_6X6_250"] = "DICT_4X4_50"
    squares: tuple[int, int] = Field((5, 7), description="ChArUco squares along the board's x (columns) and y (rows)")
    square_length: float = Field(0.035, gt=0.005, le=0.2, description="m, side of a chessboard square")
    marker_length: float = Field(0.026, gt=0.003, le=0.2, description="m, side of an ArUco marker")
    board_offset: float = Field(
        0.10, ge=0.0, le=0.5, description="m from the TCP along the approach to the board's near edge (as mounted)"
    )
    poses: int = Field(12, ge=4, le=100, description="poses generated in the camera's view")
    joint_poses: list[Joint6] | None = Field(None, description="rad; the poses to use instead of generated ones")
    view_center: Vec3 | None = Field(
        None, description="m, world; where the board's centre goes (default: 0.30 m above the work area's centre)"
    )
    view_spread: float = Field(0.08, ge=0.0, le=0.3, description="m; board centres within this of view_center")
    tilt_deg: float = Field(25.0, ge=0.0, le=60.0, description="the board turns up to this from facing the camera")
    settle_s: float = Field(0.3, ge=0.0, le=10.0, description="s to wait at a pose before the picture")
    seed: int = Field(0, ge=0, description="seed of the generated poses")
    min_poses: int = Field(8, ge=3, le=100, description="poses with the board detected needed for a solution")
    min_corners: int = Field(8, ge=4, description="ChArUco corners a detection needs")
    max_reprojection_px: float = Field(
        1.5, gt=0.0, le=50.0, description="largest per-pose RMS reprojection error of the corners accepted"
    )
    max_residual_mm: float = Field(
        5.0,
        gt=0.0,
        le=100.0,
        description="mm; largest per-pose board position residual (solution vs that view, at its corners' centre)"
        " across the line of sight accepted",
    )
    max_depth_residual_mm_at_1m: float = Field(
        20.0,
        gt=0.0,
        le=500.0,
        description="mm; the same along the line of sight, for a board 1 m away: a single view's depth error"
        " grows with the square of its distance, so the limit at z m is this x z^2; the mean over n poses"
        " (each divided by its z^2) is held to this / sqrt(n)",
    )

    min_rotation_spread_deg: float = Field(
        15.0,
        ge=0.0,
        le=90.0,
        description="the axes of the board's turns between poses must be at least this far apart somewhere:"
        " turns about one axis leave the camera's position along it free",
    )
    max_prior_offset_m: float = Field(
        0.25, gt=0.0, le=5.0, description="m; a solution farther from the configured rough camera pose is refused"
    )
    max_prior_angle_deg: float = Field(
        30.0, gt=0.0, le=180.0, description="a solution turned more than this from the rough pose is refused"
    )

    @model_validator(mode="after")
    def _marker_in_square(self) -> CalibrationConfig:
        if self.marker_length >= self.square_length:
            raise ValueError(f"marker_length {self.marker_length} must be below square_length {self.square_length}")
        if min(self.squares) < 2:
            raise ValueError(f"squares {self.squares}: a ChArUco board needs at least 2 x 2")
        return self
