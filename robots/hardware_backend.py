"""The ``ur_robotiq`` backend: a real cell of a UR arm (RTDE), a Robotiq 2F-85 (URCap socket) and a
RealSense camera, with a wall clock. Selected by ``backend = "ur_robotiq"``; settings in
``[hardware]`` (see robots/settings/hardware.py and docs/backends.md).

``hardware.drivers = "module:function"`` names what the drivers connect to instead of the real
devices (``function(settings) -> HardwareDrivers``): the virtual cell (``robots.virtual:drivers``),
or a test's fakes. The arm, gripper and camera are still this backend's own drivers.
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Callable
from dataclasses import dataclass

from robots.clocks import WallClock
from robots.errors import HardwareError, SetupError
from robots.hal import CellHardware, Clock, DepthCamera
from robots.robotiq import RobotiqGripper
from robots.settings import CellSettings
from robots.types import CameraFrame, CameraIntrinsics, CameraSpecs
from robots.ur import URArm
from robots.ur.rtde_loader import DashboardFactory, RTDEFactory

BACKEND_NAME = "ur_robotiq"
CameraFactory = Callable[[CellSettings, Clock], DepthCamera]


@dataclass
class HardwareDrivers:
    """What a ``hardware.drivers`` function hands the backend; None keeps the real device."""

    rtde_factory: RTDEFactory | None = None
    dashboard_factory: DashboardFactory | None = None  # the controller's dashboard server (unlocks)
    robotiq_address: tuple[str, int] | None = None  # the URCap socket to connect to
    camera_factory: CameraFactory | None = None
    clock: Clock | None = None  # a cell that keeps its own time (the virtual cell's simulator)
    closer: Callable[[], None] | None = None  # after the drivers disconnected: stop what was started


def load_drivers(target: str, config: CellSettings) -> HardwareDrivers:
    """Import ``module:function`` from ``hardware.drivers`` and call it; errors name the field."""
    where = f"hardware.drivers = {target!r}"
    module, _, name = target.partition(":")
    try:
        fn = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise SetupError(f"{where}: cannot load it ({type(exc).__name__}: {exc})") from None
    if not callable(fn):
        raise SetupError(f"{where}: {name} is not a function")
    drivers = fn(config)
    if not isinstance(drivers, HardwareDrivers):
        raise SetupError(f"{where}: returned {type(drivers).__name__}, not robots.hardware_backend.HardwareDrivers")
    return drivers


class NoCamera(DepthCamera):
    """``hardware.camera = "none"``: a cell without a camera; capture() says so."""

    def __init__(self) -> None:
        self.specs = CameraSpecs(
            name="none", intrinsics=CameraIntrinsics(16, 16, 1.0, 1.0, 8.0, 8.0), min_depth=0.1, max_depth=0.2
        )

    def capture(self) -> CameraFrame:
        raise HardwareError("this cell has no camera (hardware.camera = 'none')")


def make_backend(
    config: CellSettings,
    *,
    rtde_factory: RTDEFactory | None = None,
    dashboard_factory: DashboardFactory | None = None,
    camera_factory: CameraFactory | None = None,
) -> CellHardware:
    """Connect to every device of the cell; on a failure, disconnect the ones already opened.

    ``rtde_factory`` / ``camera_factory`` replace the real drivers' connections (tests, shadow
    runs); so does ``hardware.drivers``."""
    hw = config.hardware
    drivers = load_drivers(hw.drivers, config) if hw.drivers else HardwareDrivers()
    opened: list[Callable[[], None]] = [drivers.closer] if drivers.closer is not None else []
    clock = drivers.clock or WallClock()
    robotiq = hw.robotiq
    if drivers.robotiq_address is not None:
        robotiq = robotiq.model_copy(update=dict(zip(("host", "port"), drivers.robotiq_address, strict=True)))
    camera_factory = camera_factory or drivers.camera_factory
    try:
        arm = URArm(
            hw.ur,
            config.robot,
            rtde_factory=rtde_factory or drivers.rtde_factory,
            dashboard_factory=dashboard_factory or drivers.dashboard_factory,
        )
        opened.append(arm.disconnect)
        gripper = RobotiqGripper(
            robotiq, default_speed=config.gripper.close_speed, default_force=config.gripper.close_force
        )
        opened.append(gripper.disconnect)
        camera = _camera(config, clock, camera_factory)
        cam_close = getattr(camera, "close", None)
        if callable(cam_close):
            opened.append(cam_close)
    except BaseException:
        _close_all(opened)
        raise
    return CellHardware(
        arm=arm,
        gripper=gripper,
        camera=camera,
        clock=clock,
        backend_name=BACKEND_NAME,
        closer=lambda: _close_all(opened),
    )


def _camera(config: CellSettings, clock: Clock, factory: CameraFactory | None) -> DepthCamera:
    if factory is not None:
        return factory(config, clock)
    if config.hardware.camera == "realsense":
        from robots.realsense import RealSenseCamera
        from robots.ur.arm import world_T_base

        base = world_T_base(config.robot)[:3, 3]
        return RealSenseCamera(config.hardware.realsense, clock, name=config.camera.name, base=base)
    return NoCamera()


def _close_all(closers: list[Callable[[], None]]) -> None:
    for close in reversed(closers):
        with contextlib.suppress(Exception):  # closing must reach every device
            close()
