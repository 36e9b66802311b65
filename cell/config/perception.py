"""Config of perception (depth -> cloud, support plane) and GPG candidate sampling."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from robots.settings.base import Section

Vec3 = tuple[float, float, float]


CROP_AROUND = 0.10  # m of crop around the work-area square
CROP_BELOW, CROP_ABOVE = 0.05, 0.40  # m below and above the table top


def work_area_crop(world: Any, table_z: float) -> tuple[Vec3, Vec3]:
    """The crop of a work area (``[world]``) whose table top is at ``table_z``: its square plus
    ``CROP_AROUND``, from ``CROP_BELOW`` under the table top to ``CROP_ABOVE`` over it."""
    cx, cy = world.work_area_center
    half = world.work_area_size / 2 + CROP_AROUND
    return (cx - half, cy - half, table_z - CROP_BELOW), (cx + half, cy + half, table_z + CROP_ABOVE)


class PerceptionConfig(Section):
    crop_min: Vec3 = Field((0.25, -0.25, -0.05), description="work-area box, world frame (m), lower corner")
    crop_max: Vec3 = Field((0.75, 0.25, 0.40), description="work-area box, world frame (m), upper corner")
    crop_source: Literal["world", "set"] = Field(
        "world",
        description="'world': in a cell's config the box is [world]'s work area + 10 cm around, from 5 cm below"
        " the table top to 40 cm above it (crop_min/max then say what it came to); 'set': crop_min/max as given"
        " (setting either makes it 'set')",
    )
    max_depth: float = Field(3.0, gt=0.0, description="depth readings beyond this (m) are dropped")
    voxel_size: float = Field(0.003, ge=0.0, description="voxel downsampling (m); 0 keeps every point")
    normal_radius: float = Field(0.012, gt=0.0, description="normal estimation radius (m)")
    normal_max_nn: int = Field(30, ge=3)
    plane_distance: float = Field(0.004, gt=0.0, description="RANSAC inlier distance (m)")
    plane_iterations: int = Field(200, ge=10)
    plane_max_tilt_deg: float = Field(
        20.0, ge=0.0, le=90.0, description="the support plane's normal must be this close to world +z"
    )
    plane_min_fraction: float = Field(0.05, ge=0.0, le=1.0, description="min share of points on the plane")
    plane_min_points: int = Field(200, ge=3)
    expected_plane_height: float | None = Field(
        None, description="if set, a plane more than plane_height_tolerance away from z = this is rejected"
    )
    plane_height_tolerance: float = Field(0.03, gt=0.0)
    remove_margin: float = Field(
        0.006, ge=0.0, description="points closer than this above the plane (or below it) are table"
    )
    min_points: int = Field(30, ge=1, description="fewer object points than this -> not ok (empty scene)")
    remove_fixtures: bool = Field(
        True, description="take the bin's box (world.bin_*) out of the cloud: its points are the bin or what it holds"
    )
    fixture_margin: float = Field(
        0.005,
        ge=0.0,
        le=0.2,
        description="m the bin's footprint is grown by for that (depth noise on its walls; an object against "
        "a wall loses this much of its side)",
    )
    remove_robot: bool = Field(
        True, description="take the robot's own body (its collision boxes at the joints it stands at) out of the cloud"
    )
    robot_margin: float = Field(0.02, ge=0.0, le=0.2, description="m those boxes are grown by for that")
    seed: int = Field(0, description="seed of open3d's RANSAC")

    @model_validator(mode="before")
    @classmethod
    def _a_crop_given_is_set(cls, data: Any) -> Any:
        """A crop written in a config is the user's (a run folder's config also says its source)."""
        if isinstance(data, dict) and ({"crop_min", "crop_max"} & data.keys()) and "crop_source" not in data:
            data = {**data, "crop_source": "set"}
        return data

    @model_validator(mode="after")
    def _box_ordered(self) -> PerceptionConfig:
        for i, (lo, hi) in enumerate(zip(self.crop_min, self.crop_max, strict=True)):
            if lo >= hi:
                raise ValueError(f"crop_min[{i}] = {lo} must be below crop_max[{i}] = {hi}")
        return self


class SamplingConfig(Section):
    num_samples: int = Field(200, ge=1, le=100000, description="sample points drawn from the cloud")
    search_voxel: float = Field(
        0.005, ge=0.0, description="the search and collision use the cloud downsampled to this (m); 0 = as given"
    )
    frame_radius: float = Field(0.012, gt=0.0, description="neighbourhood for the local frame (m)")
    frame_max_nn: int = Field(40, ge=3)
    num_orientations: int = Field(8, ge=1, le=64, description="hand rotations about the curvature axis")
    num_slides: int = Field(9, ge=1, le=64, description="finger placements along the closing axis")
    threads: int = Field(
        2, ge=1, le=64, description="threads of the hand search's compiled push (it runs without Python's lock)"
    )
    start_back: float = Field(
        0.02, ge=0.0, description="the approach starts with the fingertips this far before the point (m)"
    )
    palm_clearance: float = Field(0.002, ge=0.0, description="gap left between palm and object (m)")
    min_points_in_hand: int = Field(10, ge=1, description="cloud points needed in the closing area")
    # the paper's three support-surface changes
    discard_near_support: bool = Field(True, description="change 1: no sample points near the support")
    support_distance: float = Field(0.015, ge=0.0, description="change 1 distance (m)")
    reject_from_below: bool = Field(True, description="change 2: drop grasps approaching from below")
    max_approach_up: float = Field(
        0.0, ge=-1.0, le=1.0, description="change 2: largest allowed approach . plane normal"
    )
    max_approach_tilt_deg: float = Field(
        180.0,
        ge=0.0,
        le=180.0,
        description="drop grasps approaching more than this off straight down onto the support (deg; 180: "
        "no limit; 60 helps large objects seen from one view, costs small ones their side grasps)",
    )
    pull_back: bool = Field(True, description="change 3: pull a colliding grasp back along -approach")
    max_pull_back: float = Field(0.03, ge=0.0, description="change 3: farthest pull-back (m)")
    plane_margin: float = Field(0.002, ge=0.0, description="the hand must stay this far above the plane (m)")
    width_margin: float = Field(
        0.006,
        ge=0.0,
        description="drop a candidate whose closing-area points span more than the opening less this (m): "
        "the close would end at the end of the stroke",
    )
    min_grasp_depth: float = Field(
        0.0,
        ge=0.0,
        description="drop a candidate on an object that goes on past the closed pads when its cloud between the "
        "fingers reaches less than this far in from the fingertips (m): the pads' tips would hold an edge. "
        "0 = no check (the default: 0.025 helped heavy YCB objects and hurt light ones, docs/hand.md)",
    )
    min_pad_contact: float = Field(
        0.004,
        ge=0.0,
        description="drop a candidate where a pad, closing down the 2F-85's arc, would first meet the cloud only "
        "within this far up from its tip (m): its edge presses on a slope and holds nothing in the lift "
        "(0 = no check)",
    )
    # free space: a finger may only go where the camera looked through (cell.grasping.visibility)
    min_seen_finger_face: float = Field(
        0.5,
        ge=0.0,
        le=1.0,
        description="each finger's inner face must have been seen free over this fraction (0 = no check)",
    )
    seen_free_tolerance: float = Field(
        0.004, ge=0.0, description="a view sees a point free when its depth there lies this much beyond it (m)"
    )
    min_seen_closing_gap: float = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description="each pad's way in (from the open finger to the nearest observed point between the fingers) "
        "must have been seen free over this fraction: what no view saw there may be more of the object, wider "
        "than the cloud's span (0 = no check)",
    )
    # scoring crop
    crop_points: int = Field(500, ge=1, le=8192, description="points per candidate crop (N)")
    crop_min_points: int = Field(50, ge=1, description="candidates with a smaller crop are dropped")
    max_candidates: int = Field(0, ge=0, description="keep at most this many (0 = all)")
    seed: int = Field(0)
