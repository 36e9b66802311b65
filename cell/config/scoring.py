"""Config of grasp scoring: which scorer, the network's input, CPU inference settings."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from robots.settings.base import Section


class ScoringConfig(Section):
    scorer: Literal["pointnetgpd", "gpd", "antipodal", "random"] = "pointnetgpd"
    classes: Literal[2, 3] = Field(
        2, description="which shipped pointnetgpd model (2 or 3; the 2-class one is stronger)"
    )
    points: int = Field(0, ge=0, le=4096, description="points per crop fed to the network; 0 = the model's own count")
    weights: str | None = Field(None, description="weights file; None = the weights shipped in the package")
    threads: int = Field(2, ge=1, le=256, description="torch CPU threads for inference")
    precision: Literal["auto", "fp32", "bf16"] = Field(
        "auto",
        description="PointNet matrix products: bf16 where the CPU has bf16 units (AMX, AVX512-BF16), else fp32; "
        "auto picks by the CPU, and `cell run` writes the choice into the run's config (scores differ in the "
        "3rd-4th digit between the two; fp32 runs fp32 on any machine)",
    )
    batch_size: int = Field(
        8,
        ge=1,
        le=4096,
        description="candidates per forward pass (small chunks keep activations in cache); PointNet batches "
        "batch_size x points distinct crop points per pass",
    )
    min_points: int = Field(
        1, ge=1, description="a crop with fewer points gets quality 0 (nothing between the fingers)"
    )
    seed: int = Field(0, description="seed for resampling crops and for the random scorer")
    cascade_points: int = Field(
        64,
        ge=0,
        le=4096,
        description="PointNet in two passes: this many of each crop's points rank every candidate, then only the "
        "best cascade_keep get the full crop (0, or as many as the model's own count: one full pass for all)",
    )
    cascade_keep: int = Field(64, ge=1, le=100000, description="candidates the full pass scores after the first one")
