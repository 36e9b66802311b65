"""The virtual cell: the ``ur_robotiq`` backend's own drivers talking to a simulated UR5, 2F-85 and
RealSense (``robots.virtual.cell``). Select it with ``hardware.drivers = "robots.virtual:drivers"``
(examples/virtual_cell.toml); docs/hardware.md says what it is for.

It lives in the device layer because it is a device: a stand-in for the controller, the URCap and
the camera, below the drivers, speaking their protocols. Nothing above ``robots`` imports it (the
backend loads it by name from the config), so the supervisor and execution run on it exactly as on
a real cell.
"""

from __future__ import annotations

from robots.hal import Clock
from robots.hardware_backend import HardwareDrivers
from robots.settings import CellSettings
from robots.virtual.cell import VirtualCell
from robots.virtual.rtde import VirtualFaults


def drivers(settings: CellSettings, faults: VirtualFaults | None = None) -> HardwareDrivers:
    """Start a virtual cell and say how the real drivers reach it (``hardware.drivers``)."""
    return drivers_for(VirtualCell(settings, faults))


def drivers_for(cell: VirtualCell) -> HardwareDrivers:
    from robots.realsense.camera import RealSenseCamera
    from robots.ur.arm import world_T_base
    from robots.virtual.realsense import VirtualRealSense

    def camera(cfg: CellSettings, clock: Clock) -> RealSenseCamera:
        base = world_T_base(cfg.robot)[:3, 3]
        return RealSenseCamera(
            cfg.hardware.realsense, clock, name=cfg.camera.name, sdk=VirtualRealSense(cell), base=base
        )

    return HardwareDrivers(
        rtde_factory=cell.controller.factory,
        dashboard_factory=cell.controller.dashboard,
        robotiq_address=(cell.urcap.host, cell.urcap.port),
        camera_factory=camera,
        clock=cell.clock,
        closer=cell.close,
    )


__all__ = ["VirtualCell", "VirtualFaults", "drivers", "drivers_for"]
