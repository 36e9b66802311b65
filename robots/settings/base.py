"""Base model of every settings/config section (the device layer's and the cell's): unknown fields
are errors, values are validated, and no float may be NaN or infinite (a non-finite limit would
turn every ``value < limit`` check off)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False, allow_inf_nan=False)
