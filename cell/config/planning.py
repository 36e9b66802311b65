"""Config of motion planning: IK, planning scene, path planner, timing and the grasp motion."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from robots.settings.base import Section

Vec3 = tuple[float, float, float]


class PlanningConfig(Section):
    # inverse kinematics
    ik_position_tolerance: float = Field(1e-4, gt=0.0, description="m; a solution's TCP position error")
    ik_rotation_tolerance: float = Field(1e-3, gt=0.0, description="rad; a solution's TCP rotation error")
    ik_dls_seeds: int = Field(4, ge=0, le=64, description="extra seeds for damped least squares (fallback)")
    ik_dls_iterations: int = Field(100, ge=1)
    # planning scene (the table, bin and pedestal it holds: the [world] section)
    octree_resolution: float = Field(0.01, gt=0.001, le=0.1, description="m; voxel size of the observed scene")
    table_clearance: float = Field(0.005, ge=0.0, description="m; observed points this close to the table are table")
    # paths
    planner: Literal["rrtconnect", "rrt", "prm"] = "rrtconnect"
    planner_timeout: float = Field(1.0, gt=0.0, le=60.0, description="s of wall time per joint-space query")
    simplify_time: float = Field(0.05, ge=0.0, le=10.0, description="s of wall time for OMPL path simplification")
    edge_resolution: float = Field(
        0.04, gt=0.0, description="rad; max joint step between checked states (about 4 cm at 1 m reach)"
    )
    cartesian_step: float = Field(0.01, gt=0.0, description="m; step of straight-line approach/retreat")
    cartesian_max_joint_jump: float = Field(0.3, gt=0.0, description="rad; bigger IK jumps break a line")
    planner_seed: int = 0
    # grasp motion
    approach_offset: float = Field(0.10, gt=0.0, le=0.5, description="m behind the grasp along its approach axis")
    finger_contact_distance: float = Field(
        0.03, ge=0.0, le=0.2, description="m of the approach where fingers may touch"
    )
    lift_height: float = Field(0.15, gt=0.0, le=1.0, description="m straight up after closing")
    hang_clearance: float = Field(
        0.10,
        ge=0.0,
        le=0.5,
        description="m; the lift goes higher than lift_height where the perceived object could hang from the grip "
        "(its farthest observed point from the grasp) and still touch the table: by this much above the table "
        "(a rim held at its edge slides some cm in the grip)",
    )
    max_lift_height: float = Field(0.40, gt=0.0, le=1.0, description="m; the highest such a lift goes")
    drop_height: float = Field(
        0.25, gt=0.0, le=1.0, description="m above the bin's rim for the TCP at the drop: the highest it lets go"
    )
    min_drop_height: float = Field(
        0.25,
        gt=0.0,
        le=1.0,
        description="m; lower, down to this, where the held object's farthest observed point from the TCP "
        "plus drop_clearance allows (= drop_height: always at drop_height)",
    )
    drop_clearance: float = Field(0.05, ge=0.0, le=0.5, description="m between the held object and the bin's rim")
    bin_padding: float = Field(
        0.02,
        ge=0.0,
        le=0.2,
        description="m the bin's walls and floor are grown by in the planning scene: the arm and what it holds "
        "keep this far from them (less than drop_clearance, or no drop pose is free)",
    )
    drop_centre: Literal["object", "tcp"] = Field(
        "object",
        description="over the bin's centre at the drop: the held object's observed footprint (the TCP moved and "
        "the yaw chosen so that it lies inside the bin's walls where it can) or the TCP",
    )
    drop_max_offset: float = Field(
        0.07,
        ge=0.0,
        le=0.5,
        description="m; how far from the bin's centre, in x and in y, the TCP may go to centre the object",
    )
    tip_clearance: float = Field(
        0.004, ge=0.0, description="m; closed fingertips (pads rise along the approach) stay this far above the table"
    )
    max_table_shift: float = Field(
        0.015, ge=0.0, description="m; a grasp may be backed off along its approach this far to keep that clearance"
    )
    attach_depth: float = Field(0.08, ge=0.0, description="m past the fingertips still counted as the object")
    attach_half_height: float = Field(0.05, gt=0.0, description="m; half size of the object box across the jaws")
    ik_candidates: int = Field(2, ge=1, le=16, description="IK solutions of the grasp pose tried before rejecting")
    # the guarded approach (on an arm that feels contact)
    approach_guard_force: float = Field(
        10.0, ge=0.0, le=200.0, description="N; the approach stops at a contact felt above this (0: not guarded)"
    )
    approach_guard_max_force: float = Field(
        10.0,
        ge=0.0,
        le=200.0,
        description="N; across the approach (a pad sliding along a side) the approach stops above this (>= the force)",
    )
    preshape_clearance: float = Field(
        0.0,
        ge=0.0,
        le=0.1,
        description="m; the jaws open for the approach only so far that each pad stands this far beyond the "
        "farthest observed point between them (0: fully open, as the paper's hand)",
    )
    early_close_min_points: int = Field(
        10, ge=1, description="perceived target points between the jaws where it stopped to close there"
    )
    back_off_speed_scale: float = Field(
        0.1, gt=0.0, le=1.0, description="fraction of the velocity/acceleration limits when backing off a contact"
    )
    # timing
    carry_speed_scale: float = Field(
        0.5, gt=0.0, le=1.0, description="fraction of the velocity/acceleration limits while carrying (transit)"
    )
    approach_speed_scale: float = Field(
        0.25, gt=0.0, le=1.0, description="fraction of the velocity/acceleration limits for approach and lift"
    )
    control_rate_hz: float = Field(240.0, gt=0.0, le=2000.0, description="sample rate of the planned trajectories")
    gridpoints_per_segment: int = Field(20, ge=2, description="TOPP-RA grid density")
    # verify (what a real robot knows)
    verify_closed_margin: float = Field(0.004, ge=0.0, description="m over fully closed that still means empty")
    verify_open_margin: float = Field(0.003, ge=0.0, description="m under the commanded opening that still means empty")
    verify_hold_time: float = Field(0.5, ge=0.0, le=10.0, description="s to hold before re-checking the width")
    verify_slip_tolerance: float = Field(0.003, ge=0.0, description="m of width change during the hold that means slip")

    @model_validator(mode="after")
    def _drop_range(self) -> PlanningConfig:
        if self.min_drop_height > self.drop_height:
            raise ValueError(
                f"min_drop_height = {self.min_drop_height} m must not exceed drop_height = {self.drop_height} m"
            )
        return self
