"""Scenes of the simulated experiment: each round clears the world, resets the arm (safety, allowed
contacts, home pose) and builds the protocol's scene (``cell.experiment.sim.scenes``) from the
round's seed; the simulator's truth about it is the ``SimGroundTruth`` oracle."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cell.experiment.episode import RoundSkipped
from cell.experiment.sim.oracle import SimGroundTruth
from cell.experiment.sim.probe import ProbedGripper
from cell.experiment.sim.scenes import SceneCapacityError, build_scene
from robots.sim.objects import find_object, list_objects

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from cell.config import CellConfig
    from robots.sim.backend import SimCell


class SimScene:
    """Builds each round's scene in the simulated cell's world."""

    def __init__(
        self,
        cell: SimCell,
        config: CellConfig,
        *,
        home_q: Any = None,
        after_reset: Any = None,
        probe: bool = True,
        round_index: int = 0,
    ) -> None:
        self.cell = cell
        self.config = config
        self.home_q = np.asarray(config.robot.home if home_q is None else home_q, dtype=float)
        self.after_reset = after_reset  # e.g. park the floating hand
        self.oracle = SimGroundTruth(cell, config, probe=probe)
        if self.oracle.probe is not None:  # the probe hears the gripper's commands (the close, the release)
            cell.gripper = ProbedGripper(cell.gripper, self.oracle.probe)
        # the single protocol takes the listed objects in turn: round r gets name r mod n (a fresh
        # scene per round starts at its round's index, as ``parallel.round_config`` does)
        self._resets = round_index - 1
        scfg = config.scene
        objects_dir = None if scfg.objects_dir is None else Path(scfg.objects_dir)
        specs = list_objects(scfg.object_set, objects_dir)
        if scfg.object_names:
            specs = [find_object(specs, n) for n in scfg.object_names]
        self.specs = specs

    def reset(self, seed: int) -> int:
        self._resets += 1
        world, controls = self.cell.world, self.cell.controls
        world.clear_objects()
        controls.reset_safety()
        controls.clear_allowed_contacts()
        controls.move_to(self.home_q)
        if self.after_reset is not None:
            self.after_reset()
        self.cell.gripper.open()
        rng = np.random.default_rng(seed)
        scfg = self.config.scene.model_copy(update={"seed": seed})
        names = scfg.object_names or []
        if scfg.protocol == "single" and len(names) > 1:  # Table II: the listed objects in turn
            scfg = scfg.model_copy(update={"object_names": [names[self._resets % len(names)]]})
        try:
            build_scene(world, scfg, rng)
        except SceneCapacityError as exc:  # this seed's objects do not fit: skip the round, not the run
            raise RoundSkipped(str(exc)) from exc
        fell = self.oracle.after_attempt()  # anything that fell off while settling does not count
        outside = self.oracle.drop_outside_area()  # nor what came to rest outside the area the cell is asked to clear
        gone = _set_aside(fell.in_bin + fell.off_table, outside)
        if gone:  # said, not silent: an object of the user's that never lands in the area is never tried
            log.warning("scene seed %d: %s", seed, gone)
        if not world.objects:  # a round with nothing to clear is not a cleared round
            raise RoundSkipped(f"no object of this scene stayed in the work area while it settled ({gone})")
        return len(world.objects)


def _set_aside(fell: tuple[str, ...], outside: tuple[str, ...]) -> str:
    parts = []
    if fell:
        parts.append(f"{', '.join(fell)} fell off the table")
    if outside:
        parts.append(f"{', '.join(outside)} came to rest on the table outside the work area")
    return "; ".join(parts) + ("; set aside" if parts else "")
