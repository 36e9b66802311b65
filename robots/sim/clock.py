"""Sim clock: simulated seconds; ``sleep`` steps the physics (the arm and gripper keep holding)."""

from __future__ import annotations

import math

from robots.hal import Clock
from robots.sim.world import SimWorld


class SimClock(Clock):
    def __init__(self, world: SimWorld) -> None:
        self.world = world

    def now(self) -> float:
        return self.world.time

    def sleep(self, seconds: float) -> None:
        if seconds < 0:
            raise ValueError(f"cannot sleep a negative time ({seconds} s)")
        self.world.step(math.ceil(seconds / self.world.time_step - 1e-9))
