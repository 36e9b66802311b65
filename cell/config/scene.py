"""Config of the clutter-removal experiment's scenes: protocol, object count and set, seed.

Where the objects go (the work area) is a property of the cell (``[world]``); what is placed there
per round is this section's.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from robots.settings.base import Section


class SceneConfig(Section):
    @model_validator(mode="before")
    @classmethod
    def _named_set(cls, data: Any) -> Any:
        """A named set fixes the library; with the single protocol its objects are taken in turn."""
        if not isinstance(data, dict) or data.get("named_set") is None:
            return data
        from cell.config.object_sets import get_object_set

        named = get_object_set(str(data["named_set"]))  # ValueError -> a config error naming the field
        lib = data.get("object_set")
        if lib is not None and lib != named.library:
            raise ValueError(f"named_set {named.name!r} holds {named.library} objects, not object_set {lib!r}")
        data = {**data, "object_set": named.library}
        if data.get("protocol", "pile") == "single" and not data.get("object_names"):
            data["object_names"] = list(named.names)
        return data

    protocol: Literal["pile", "packed", "single"] = "pile"
    objects: int = Field(5, ge=1, le=30)
    object_set: Literal["procedural", "primitives", "ycb"] = "procedural"
    objects_dir: str | None = None
    object_names: list[str] | None = None
    named_set: str | None = Field(
        None, description="a named object set (cell/config/object_sets.py, e.g. ycb-train): objects are drawn from it"
    )
    seed: int = Field(0, ge=0, le=2**63 - 1, description="seed of the first scene (round r uses seed + r)")
    object_friction: float | None = Field(
        None, gt=0.0, description="lateral friction of every object; None: each URDF's <contact>, else 1.0"
    )
    object_mass: float | None = Field(None, gt=0.0, description="kg; None keeps each URDF's mass")
    object_scale: float = Field(1.0, gt=0.0)
    reset: Literal["each_round", "none"] = Field(
        "each_round",
        description="each_round: every round starts on a new scene (built from its seed in simulation, set by the "
        "operator on hardware); none (hardware runs): the scene is set once, later rounds go on with what is left "
        "and the run ends when the area is clear",
    )
