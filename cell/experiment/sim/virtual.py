"""The virtual cell's stand-in for the operator: when a hardware run asks for a round's scene, the
simulator behind the virtual devices builds it from the round's seed (the same builders and seeds
as a simulated run), so one command clears a pile through the real backend's drivers."""

from __future__ import annotations

import numpy as np

from cell.config import CellConfig
from cell.experiment.episode import RoundSkipped
from cell.experiment.sim.scenes import SceneCapacityError, build_scene
from robots.hal import CellHardware
from robots.ur import URArm
from robots.virtual.cell import VirtualCell
from robots.virtual.rtde import VirtualRTDEControl


def virtual_cell_of(hw: CellHardware) -> VirtualCell | None:
    """The virtual cell behind a ``ur_robotiq`` cell's arm, or None on a real one."""
    arm = hw.arm
    if isinstance(arm, URArm) and isinstance(arm.control, VirtualRTDEControl):
        cell = arm.control.controller.cell
        return cell if isinstance(cell, VirtualCell) else None
    return None


MOUNT_ERROR_M = (0.004, -0.003, 0.0)  # the board clamped this far off its nominal place (board frame) ...
MOUNT_ERROR_DEG = 2.0  # ... and turned this much in its plane


class VirtualOperator:
    def __init__(self, cell: VirtualCell, config: CellConfig) -> None:
        self.cell, self.config = cell, config

    def say(self, text: str) -> None:
        pass  # nobody is there to read it

    def mount_board(self, image: np.ndarray, size: tuple[float, float], T_tcp_board: np.ndarray) -> None:
        """``cell calibrate``: the board, textured on a thin plate, rides on the simulated TCP, clamped
        a little off the nominal mount (as a hand would: the calibration measures the mount)."""
        off = np.eye(4)
        a = np.radians(MOUNT_ERROR_DEG)
        off[:3, :3] = [[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]]
        off[:3, 3] = MOUNT_ERROR_M
        self.cell.mount_board(image, size, np.asarray(T_tcp_board, float) @ off)

    def scene_set(self, round_index: int, seed: int, objects: int) -> int:
        """Clear the table and the bin, build the round's scene, take away what fell off."""
        world = self.cell.world
        scfg = self.config.scene.model_copy(update={"seed": seed, "objects": objects})
        with self.cell.lock:
            world.clear_objects()
            try:
                build_scene(world, scfg, np.random.default_rng(seed))
            except SceneCapacityError as exc:  # as in a simulated run: skip the round, not the run
                raise RoundSkipped(str(exc)) from exc
            x0, x1, y0, y1 = self.config.world.table_extent
            for o in list(world.objects):
                lo, hi = world.aabb(o.body_id)
                c = (lo + hi) / 2
                if c[2] < world.table_height - 0.02 or not (x0 <= c[0] <= x1 and y0 <= c[1] <= y1):
                    world.remove_object(o.body_id)
            return len(world.objects)
