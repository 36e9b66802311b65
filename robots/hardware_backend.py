"""The ``ur_robotiq`` backend: a real cell of a UR arm (RTDE), a Robotiq 2F-85 (URCap socket) and a
RealSense camera, with a wall clock. Selected by ``backend = "ur_robotiq"``; settings in
``[hardware]`` (see robots/settings/hardware.py and docs/backends.md).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

from robots.clocks import WallClock
from robots.errors import HardwareError
from robots.hal import CellHardware, Clock, DepthCamera
from robots.robotiq import RobotiqGripper
from robots.settings import CellSettings
from robots.types import CameraFrame, CameraIntrinsics, CameraSpecs
from robots.ur import URArm
from robots.ur.rtde_loader import RTDEFactory

BACKEND_NAME = "ur_robotiq"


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
    camera_factory: Callable[[CellSettings, Clock], DepthCamera] | None = None,
) -> CellHardware:
    """Connect to every device of the cell; on a failure, disconnect the ones already opened.

    ``rtde_factory`` / ``camera_factory`` replace the real drivers' connections (tests, shadow runs)."""
    hw = config.hardware
    clock = WallClock()
    opened: list[Callable[[], None]] = []
    try:
        arm = URArm(hw.ur, config.robot, rtde_factory=rtde_factory)
        opened.append(arm.disconnect)
        gripper = RobotiqGripper(
            hw.robotiq, default_speed=config.gripper.close_speed, default_force=config.gripper.close_force
        )
        opened.append(gripper.disconnect)
        camera: DepthCamera
        if camera_factory is not None:
            camera = camera_factory(config, clock)
        elif hw.camera == "realsense":
            from robots.realsense import RealSenseCamera

            camera = RealSenseCamera(hw.realsense, clock, name=config.camera.name)
        else:
            camera = NoCamera()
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


def _close_all(closers: list[Callable[[], None]]) -> None:
    for close in reversed(closers):
        with contextlib.suppress(Exception):  # closing must reach every device
            close()
