"""The PyBullet backend: ``make_backend(settings) -> SimCell`` (entry point ``pybullet``)."""

from __future__ import annotations

from dataclasses import dataclass

from robots.errors import HardwareError
from robots.hal import CellHardware
from robots.settings import CellSettings
from robots.sim.arm import SimArm
from robots.sim.camera import SimCamera
from robots.sim.clock import SimClock
from robots.sim.controls import SimControls
from robots.sim.gripper import SimGripper
from robots.sim.world import SimWorld


@dataclass
class SimCell(CellHardware):
    """A simulated cell: the HAL devices, the world they live in, and what only a simulator can do
    (``controls``), which the experiment layer uses and the supervisor never sees."""

    world: SimWorld | None = None
    controls: SimControls | None = None


def make_backend(config: CellSettings) -> SimCell:
    names = [config.camera.name] + [c.name for c in config.extra_cameras]
    if len(set(names)) != len(names):
        raise HardwareError(f"camera names must be unique, got {names}")
    world = SimWorld(config)
    try:
        arm = SimArm(world, config)
        cell = SimCell(
            arm=arm,
            gripper=SimGripper(world, config.gripper, config.sim),
            camera=SimCamera(world, config.camera),
            clock=SimClock(world),
            extra_cameras={c.name: SimCamera(world, c) for c in config.extra_cameras},
            backend_name="pybullet",
            closer=world.close,
            world=world,
            controls=arm,
        )
    except BaseException:
        world.close()
        raise
    return cell
