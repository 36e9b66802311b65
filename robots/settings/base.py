"""Base model of every settings/config section (the device layer's and the cell's): unknown fields
are errors, values are validated, and no float may be NaN or infinite (a non-finite limit would
turn every ``value < limit`` check off). A number is a number: ``true`` or ``"0.3"`` where a float or
an int goes is refused (pydantic's lax mode read ``velocity_scale = true`` as 1.0, full speed)."""

from __future__ import annotations

import typing
from typing import Any

from pydantic import BaseModel, ConfigDict, field_validator
from pydantic_core import PydanticCustomError

_NUMBERS = (float, int)


def _wants_number(annotation: Any) -> bool:
    """A field typed float or int (or those or None), not bool, str or a union with them."""
    args = typing.get_args(annotation) or (annotation,)
    kinds = [a for a in args if a is not type(None)]
    return bool(kinds) and all(a in _NUMBERS for a in kinds)


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _numbers_are_numbers(cls, value: Any, info: Any) -> Any:
        field = cls.model_fields.get(info.field_name) if info.field_name else None
        if field is not None and _wants_number(field.annotation) and isinstance(value, bool | str):
            kind = type(value).__name__
            raise PydanticCustomError("number_type", "a number is wanted here, not a {kind}", {"kind": kind})
        return value
