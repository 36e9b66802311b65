"""Config of grasp-dataset generation (paper Section IV-A) and of the labels derived from it."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from robots.settings.base import Section
from robots.settings.devices import CameraConfig

# The paper's friction sweep: gamma rises through these until the grasp is antipodal.
PAPER_GAMMAS: tuple[float, ...] = (0.4, 0.45, 0.5, 0.8, 1.2, 1.6, 2.0)


class LabelThresholds(Section):
    """Quality thresholds of the class labels (paper Section V-A)."""

    two_class: float = Field(1.0 / 0.6, description="2-class: positive when quality > this")
    three_class: tuple[float, float] = Field(
        (1.0 / 1.2, 1.0 / 0.5), description="3-class: quality > [1] -> 2, > [0] -> 1, else 0"
    )

    @field_validator("three_class")
    @classmethod
    def _ascending(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not v[0] < v[1]:
            raise ValueError(f"three_class thresholds must be ascending, got {v}")
        return v


def _dataset_camera() -> CameraConfig:
    # The cell's camera model with its depth noise switched on: the network must see the noise
    # it meets at inference.
    return CameraConfig(name="dataset", depth_noise=True)


class DatasetConfig(Section):
    # --- objects
    object_sets: list[Literal["primitives", "procedural", "ycb"]] = ["primitives"]
    objects_dir: str | None = Field(None, description="folder of the ycb library (YCB layout)")
    object_names: list[str] | None = Field(None, description="only these objects (all when None)")
    max_objects: int | None = Field(None, ge=1, description="first N objects per set (sorted by name)")
    procedural_count: int = Field(20, ge=0, description="how many pybullet_data random_urdfs to use")
    test_fraction: float = Field(0.2, ge=0.0, lt=1.0, description="objects held out (split by object)")
    test_objects: list[str] | None = Field(None, description="explicit test objects (overrides the fraction)")
    require_watertight: bool = Field(True, description="skip meshes that stay open after vertex merging")
    max_object_extent: float = Field(0.5, gt=0.0, description="m; longest side above this -> skipped")
    min_object_extent: float = Field(0.005, gt=0.0, description="m; shortest side below this -> degenerate")

    # --- grasp sampling
    grasps_per_object: int = Field(100, ge=1, description="kept per object, balanced over Q_fc levels")
    candidates_per_grasp: int = Field(20, ge=1, description="candidate budget per kept grasp")
    approach_angles_per_pair: int = Field(4, ge=1, description="approach angles tried per contact pair")
    contact_cone_deg: float = Field(
        75.0, ge=0.0, lt=90.0, description="ray from p1 tilted off its normal by up to this (deg)"
    )
    contact_depth: tuple[float, float] = Field(
        (0.008, 0.032), description="m; depth of the contacts along the pads (grasp-frame x)"
    )
    approach_distance: float = Field(0.05, ge=0.0, description="m; approach path checked for collision")
    approach_steps: int = Field(5, ge=1)
    closing_clearance: float = Field(
        0.002, ge=0.0, description="m; a jaw may meet the object this much before the sampled contact"
    )
    closing_sweep: Literal["line", "pad"] = Field(
        "line", description="closing check: the jaws' line of action (dex-net) or the whole pads"
    )
    balance: bool = Field(True, description="equal numbers of grasps per Q_fc level (round robin)")

    # --- scoring
    gammas: tuple[float, ...] = PAPER_GAMMAS
    gws_weight: float = Field(0.01, ge=0.0, description="beta of Eq. 1 (alpha = 1)")
    gws_patch_radius: float = Field(0.005, gt=0.0, description="m; radius of a pad contact patch")
    gws_patch_points: int = Field(8, ge=3, description="points on the patch ring (plus its centre)")
    normal_smoothing_radius: float = Field(
        0.002, ge=0.0, description="m; face normals averaged over this radius (scan noise)"
    )

    # --- point clouds
    views: int = Field(4, ge=1, le=64)
    full_cloud: bool = Field(True, description="also a fused cloud of all views (view_kind 1)")
    view_distance: tuple[float, float] = Field((0.6, 1.0), description="m; the cell camera sits ~0.9 m away")
    view_elevation_deg: tuple[float, float] = (20.0, 75.0)
    camera: CameraConfig = Field(default_factory=_dataset_camera)
    cloud_voxel: float = Field(
        0.003,
        ge=0.0,
        description="m; voxel downsampling of every view and of the fused cloud (open3d, as perception's "
        "voxel_size, so that training crops have the density of inference crops); 0 keeps every point",
    )
    n_points: int = Field(1000, ge=8)
    min_points: int = Field(50, ge=1)

    # --- labels
    thresholds: LabelThresholds = LabelThresholds()

    @field_validator("gammas")
    @classmethod
    def _gammas_ascending(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not v or any(b <= a for a, b in zip(v, v[1:], strict=False)) or v[0] <= 0:
            raise ValueError(f"gammas must be positive and strictly ascending, got {v}")
        return v

    @model_validator(mode="after")
    def _ranges(self) -> DatasetConfig:
        for name in ("view_distance", "view_elevation_deg"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name}: lower bound {lo} above upper bound {hi}")
        if self.min_points > self.n_points:
            raise ValueError(f"min_points ({self.min_points}) above n_points ({self.n_points})")
        return self
