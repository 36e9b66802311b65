"""The box a cell's camera cloud is cropped to: the work area of ``[world]`` (its square plus 10 cm
around, from 5 cm below the table top to 40 cm above it) unless ``[perception]`` sets one. A fixed
default box followed neither: a work area moved 30 cm, or a table 50 cm higher, left the cloud
without the objects, and rounds ended "area clear" with them still on the table."""

from __future__ import annotations

from typing import Any

from cell.config.perception import PerceptionConfig

AROUND = 0.10  # m of crop around the work-area square
BELOW, ABOVE = 0.05, 0.40  # m below and above the table top


def perception_config_for(cfg: Any, table_height: float | None = None) -> PerceptionConfig:
    """The perception section, with the work-area box from ``[world]`` when the config does not
    set one; with ``table_height`` (a scene's own, measured), the box follows it and the support
    plane is expected there (``expected_plane_height``, unless set)."""
    p = cfg.perception
    if {"crop_min", "crop_max"} & p.model_fields_set:
        return p
    cx, cy = cfg.world.work_area_center
    half = cfg.world.work_area_size / 2 + AROUND
    z0 = float(cfg.world.table_top_z if table_height is None else table_height)
    update: dict[str, Any] = {
        "crop_min": (cx - half, cy - half, z0 - BELOW),
        "crop_max": (cx + half, cy + half, z0 + ABOVE),
    }
    if table_height is not None and p.expected_plane_height is None:
        update["expected_plane_height"] = z0
    return p.model_copy(update=update)
