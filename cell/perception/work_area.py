"""The box a cell's camera cloud is cropped to. By default (``perception.crop_source = "world"``)
the config itself makes it the work area's of ``[world]`` (``cell.config.perception.work_area_crop``):
a fixed default box followed neither a moved work area nor another table height, and left the
objects out of the cloud (rounds ended "area clear" with them on the table)."""

from __future__ import annotations

from typing import Any

from cell.config.perception import PerceptionConfig, work_area_crop


def perception_config_for(cfg: Any, table_height: float | None = None) -> PerceptionConfig:
    """The perception section; with ``table_height`` (a scene's own, measured) and a crop that
    follows the world, the crop follows that height and the support plane is expected there
    (``expected_plane_height``, unless set)."""
    p = cfg.perception
    if p.crop_source == "set" or table_height is None:
        return p
    lo, hi = work_area_crop(cfg.world, float(table_height))
    update: dict[str, Any] = {"crop_min": lo, "crop_max": hi}
    if p.expected_plane_height is None:
        update["expected_plane_height"] = float(table_height)
    return p.model_copy(update=update)
