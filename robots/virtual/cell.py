"""The virtual cell: a simulated UR5 + 2F-85 + camera behind the real drivers' interfaces.

One ``SimWorld`` (built from the same settings as the ``pybullet`` backend's) is driven by three
virtual devices, each speaking what the real one speaks: ur-rtde's interfaces
(``robots.virtual.rtde``), the Robotiq URCap socket on loopback (``robots.virtual.urcap`` with
``robots.virtual.gripper``) and pyrealsense2's pipeline (``robots.virtual.realsense``). The
``ur_robotiq`` backend connects to them with its own drivers (``URArm``, ``RobotiqGripper``,
``RealSenseCamera``) when ``hardware.drivers = "robots.virtual:drivers"``.

Time is the simulator's: a servoJ period, a gripper move or a ``clock.sleep`` steps the physics,
nothing else does (so a slow machine changes nothing but the wall time). One lock serialises the
threads that touch the simulator (the control loop, the URCap server, the camera).
"""

from __future__ import annotations

import math
import threading

import numpy as np
from numpy.typing import NDArray

from robots import description as D
from robots.errors import SetupError
from robots.hal import Clock
from robots.settings import CellSettings
from robots.sim.arm import SimArm
from robots.sim.camera import SimCamera
from robots.sim.gripper import SimGripper
from robots.sim.world import SimWorld
from robots.types import FloatArray
from robots.virtual.board import MountedBoard
from robots.virtual.gripper import VirtualGripperModel
from robots.virtual.rtde import VirtualController, VirtualFaults
from robots.virtual.urcap import URCapServer


def check_settings(settings: CellSettings) -> None:
    """The real drivers must describe the simulated robot, or they would check the wrong one."""
    hw, problems = settings.hardware, []
    if hw.ur.model != settings.robot.model:
        problems.append(
            f"hardware.ur.model = {hw.ur.model!r}: the virtual cell simulates robot.model = {settings.robot.model!r}"
        )
    if abs(hw.ur.tcp_offset - D.TCP_OFFSET_FROM_TOOL0) > 1e-4:
        problems.append(
            f"hardware.ur.tcp_offset = {hw.ur.tcp_offset}: the simulated 2F-85's TCP is "
            f"{D.TCP_OFFSET_FROM_TOOL0} m from tool0"
        )
    if hw.camera != "realsense":
        problems.append(f"hardware.camera = {hw.camera!r}: the virtual cell serves a RealSense, set 'realsense'")
    if problems:
        raise SetupError("the virtual cell: " + "; ".join(problems))


class VirtualClock(Clock):
    """Simulated seconds; ``sleep`` steps the physics (the arm and gripper hold their commands)."""

    def __init__(self, cell: VirtualCell) -> None:
        self.cell = cell

    def now(self) -> float:
        return self.cell.world.time

    def sleep(self, seconds: float) -> None:
        if not seconds >= 0:
            raise ValueError(f"cannot sleep {seconds} s")
        with self.cell.lock:
            self.cell.world.step(math.ceil(seconds / self.cell.world.time_step - 1e-9))


class VirtualCell:
    def __init__(self, settings: CellSettings, faults: VirtualFaults | None = None) -> None:
        check_settings(settings)
        self.settings = settings
        self.lock = threading.RLock()
        self.world = SimWorld(settings)
        try:
            self.sim_arm = SimArm(self.world, settings)  # its contact check is the controller's force monitor
            self.gripper = SimGripper(self.world, settings.gripper, settings.sim)
            self.camera = SimCamera(self.world, settings.camera)
            self.controller = VirtualController(self, faults)
            self.urcap = URCapServer(VirtualGripperModel(self)).start()
        except BaseException:
            self.world.close()
            raise
        self.clock = VirtualClock(self)
        self.boards: list[MountedBoard] = []

    def mount_board(self, image: NDArray[np.uint8], size: tuple[float, float], T_tcp_board: FloatArray) -> MountedBoard:
        """Clamp a printed board in the gripper (the operator's part of a hand-eye calibration)."""
        board = MountedBoard(self, image, size, T_tcp_board)
        self.boards.append(board)
        return board

    def before_frame(self) -> None:
        """What the camera sees is where things are now: mounted boards follow the TCP."""
        for b in self.boards:
            b.place()

    def unexpected_contact(self) -> str | None:
        """A contact a UR's force monitoring would stop on. The fingers may touch the objects (the
        grip force is far below a UR's limits); anything else above the limit is a stop."""
        self.sim_arm.clear_allowed_contacts()
        self.sim_arm.allow_contact(o.body_id for o in self.world.objects)
        return self.sim_arm.unexpected_contact()

    def felt_force(self) -> float:
        return self.sim_arm.felt_contact()[0]

    def felt_force_vector(self) -> np.ndarray:
        return self.sim_arm.felt_contact()[2]

    def now(self) -> float:
        return self.world.time

    def close(self) -> None:
        for b in self.boards:
            b.close()
        self.urcap.stop()
        with self.lock:
            self.world.close()
