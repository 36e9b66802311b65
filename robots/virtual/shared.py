"""What the virtual devices share: the simulated world and the lock that serialises the threads
touching it (``robots.virtual.cell.VirtualCell`` is one)."""

from __future__ import annotations

import threading
from typing import Protocol

import numpy as np

from robots.settings import CellSettings
from robots.sim.camera import SimCamera
from robots.sim.gripper import SimGripper
from robots.sim.world import SimWorld


class SharedWorld(Protocol):
    settings: CellSettings
    world: SimWorld
    lock: threading.RLock
    gripper: SimGripper
    camera: SimCamera

    def unexpected_contact(self) -> str | None:
        """A contact the arm's controller would stop on, described, or None."""

    def felt_force(self) -> float:
        """The contact force (N) on the wrist and everything mounted on it: what the controller's
        TCP force estimate and contact detection see."""

    def felt_force_vector(self) -> np.ndarray:
        """The net contact force (world, N) on the wrist and everything mounted on it."""

    def now(self) -> float:
        """Simulated seconds (the controller's own clock)."""

    def before_frame(self) -> None:
        """Bring what the camera sees up to now (mounted boards follow the TCP)."""
