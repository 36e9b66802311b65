"""The device layer's settings: what a backend needs to build a cell (pydantic models, validated).

``CellSettings`` holds them all; a backend factory takes one (``robots.registry``). The command
line's full config (``cell.config.CellConfig``) extends it with the sections of the layers above.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field, field_validator

from robots.settings.base import Section
from robots.settings.devices import CameraConfig, GripperConfig, RobotConfig, SimConfig, WorldConfig
from robots.settings.hardware import HardwareConfig, RealSenseConfig, RobotiqConfig, URConfig


class CellSettings(Section):
    backend: str = Field("pybullet", description="name of the backend entry point (cell.backends)")
    robot: RobotConfig = RobotConfig()
    gripper: GripperConfig = GripperConfig()
    camera: CameraConfig = CameraConfig()
    extra_cameras: list[CameraConfig] = []
    world: WorldConfig = WorldConfig()  # table, pedestal, bin, work area: what the sim builds and the planner avoids
    sim: SimConfig = SimConfig()
    hardware: HardwareConfig = HardwareConfig()
    backend_settings: dict[str, dict[str, Any]] = Field(
        default_factory=dict,
        description="a lab's own backends' settings, one table each ([backend_settings.NAME]): the "
        "backend reads and checks its own (the project's sections stay fixed: a typo there is an error)",
    )

    @field_validator("backend_settings")
    @classmethod
    def _tables_named(cls, v: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        for name in v:
            if not name.isidentifier():
                raise ValueError(f"backend_settings.{name}: a table name must be a backend's name")
        return v

    def settings_of(self, backend: str) -> dict[str, Any]:
        """The ``[backend_settings.<backend>]`` table (empty when the config has none)."""
        return dict(self.backend_settings.get(backend, {}))


__all__ = [
    "CameraConfig",
    "CellSettings",
    "GripperConfig",
    "HardwareConfig",
    "RealSenseConfig",
    "RobotConfig",
    "RobotiqConfig",
    "Section",
    "SimConfig",
    "URConfig",
    "WorldConfig",
]
