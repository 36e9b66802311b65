"""The PyBullet backend: ``make_backend(config) -> SimCell`` (entry point ``pybullet``)."""

from __future__ import annotations

from dataclasses import dataclass

from cell.config import CellConfig
from cell.types import CameraFrame
from robots.errors import HardwareError
from robots.hal import CellHardware
from robots.sim.arm import SimArm
from robots.sim.camera import SimCamera
from robots.sim.clock import SimClock
from robots.sim.gripper import SimGripper
from robots.sim.world import SimWorld


@dataclass
class SimCell(CellHardware):
    world: SimWorld | None = None


def make_backend(config: CellConfig) -> SimCell:
    names = [config.camera.name] + [c.name for c in config.extra_cameras]
    if len(set(names)) != len(names):
        raise HardwareError(f"camera names must be unique, got {names}")
    world = SimWorld(config)
    try:
        cell = SimCell(
            arm=SimArm(world, config),
            gripper=SimGripper(world, config.gripper, config.sim),
            camera=SimCamera(world, config.camera),
            clock=SimClock(world),
            extra_cameras={c.name: SimCamera(world, c) for c in config.extra_cameras},
            backend_name="pybullet",
            world=world,
        )
    except BaseException:
        world.close()
        raise
    cell._closer = world.close  # type: ignore[attr-defined]
    return cell


def capture_scene(config: CellConfig) -> tuple[CameraFrame, float]:
    """Build the configured scene (seeded by ``config.scene.seed``) in a fresh simulated cell,
    capture one frame from the main camera and close the cell: (frame, table height)."""
    from robots.sim.scenes import build_scene, scene_rng

    cell = make_backend(config)
    try:
        build_scene(cell.world, config.scene, scene_rng(config.scene.seed))
        return cell.camera.capture(), cell.world.table_height
    finally:
        cell.close()
