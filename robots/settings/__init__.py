"""The device layer's settings: what a backend needs to build a cell (pydantic models, validated).

``CellSettings`` holds them all; a backend factory takes one (``robots.registry``). The command
line's full config (``cell.config.CellConfig``) extends it with the sections of the layers above.
"""

from __future__ import annotations

from pydantic import Field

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
