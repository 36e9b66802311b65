"""Config of the supervisor: per-state timeouts, retries, termination limits, logging budget."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from robots.settings.base import Section


class StateTimeouts(Section):
    """Seconds on the backend's clock (sim time in simulation) each state is budgeted. A budget, not
    a deadline: a state that takes longer keeps its outcome and the overrun is reported (its
    transition's reason, the attempt row's ``overruns``, a warning); what hangs is stopped by the
    devices' own timeouts (a DeviceTimeoutError is the state's TIMEOUT)."""

    perceive: float = Field(10.0, gt=0.0, le=3600.0)
    sample: float = Field(30.0, gt=0.0, le=3600.0)
    score: float = Field(30.0, gt=0.0, le=3600.0)
    plan: float = Field(30.0, gt=0.0, le=3600.0)
    grasp: float = Field(40.0, gt=0.0, le=3600.0)
    verify: float = Field(10.0, gt=0.0, le=3600.0)
    drop: float = Field(30.0, gt=0.0, le=3600.0)
    recover: float = Field(30.0, gt=0.0, le=3600.0)
    unlock: float = Field(30.0, gt=0.0, le=3600.0)


class RerunLogConfig(Section):
    enabled: bool = True
    max_cloud_points: int = Field(4000, ge=100, description="the perceived cloud is downsampled to this")
    image_stride: int = Field(4, ge=1, description="camera frames are logged every Nth pixel")
    log_images: bool = True
    joint_state_stride: int = Field(8, ge=1, description="log every Nth sample of an executed trajectory")


class SupervisorConfig(Section):
    hand: Literal["arm", "floating"] = "arm"
    rounds: int = Field(1, ge=1, le=100_000)
    max_attempts: int = Field(10, ge=1, le=1000, description="grasp attempts per round before it ends")
    max_consecutive_failures: int = Field(2, ge=1, description="failed grasps in a row that end a round")
    max_plan_candidates: int = Field(10, ge=1, description="candidates tried by PLAN before giving up")
    min_score: float = Field(0.0, ge=0.0, le=1.0, description="candidates scoring below are dropped")
    max_recovers: int = Field(10, ge=1, description="RECOVERs in one round after which it ends in FAULT")
    max_unlocks: int = Field(
        3, ge=0, le=100, description="protective stops unlocked in one round; the next one is a FAULT"
    )
    max_perceive_failures: int = Field(2, ge=1, description="perception failures in a row that end a round")
    area_clear_points: int = Field(50, ge=0, description="fewer object points than this: the area is clear")
    area_clear_looks: int = Field(
        2,
        ge=1,
        le=10,
        description="frames in a row that must see the area clear before the round ends (one frame whose depth"
        " missed the objects, e.g. dark or shiny ones, ended a round with every object on the table)",
    )
    avoid_failed_grasps: bool = Field(
        True, description="rank candidates like a grasp that failed this round after all others"
    )
    failed_grasp_radius: float = Field(0.02, gt=0.0, description="m; a candidate this close to a failed grasp ...")
    failed_grasp_angle_deg: float = Field(
        30.0, gt=0.0, le=180.0, description="... and approaching within this angle of it is 'like' it"
    )
    timeouts: StateTimeouts = StateTimeouts()
    rerun: RerunLogConfig = RerunLogConfig()
