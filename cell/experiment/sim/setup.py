"""The simulated cells of one run: a fresh cell per round (a round never depends on the rounds
before it, so a run gives the same rows in one process, with N workers or resumed), with its scene
provider (and ground-truth oracle) and the stages the supervisor drives it with (arm or floating
hand). The scorer is loaded once and shared by every round."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from cell.errors import UserError
from cell.experiment.episode import RoundParts
from cell.experiment.sim.contact import SimContactPolicy
from cell.experiment.sim.scene import SimScene
from cell.supervisor.stages import RealStages
from robots.registry import make_cell
from robots.sim.backend import SimCell
from robots.sim.scripted import joint_move

if TYPE_CHECKING:
    from cell.config import CellConfig


def sim_parts(hw: SimCell, config: CellConfig, scorer: Any = None, round_index: int = 0) -> RoundParts:
    """(cell, stages, scene) for ``supervisor.hand`` = arm or floating; ``round_index``: the round
    these parts run (which of the single protocol's objects it takes)."""
    if config.supervisor.hand == "floating":
        from cell.experiment.sim.floating import FloatingStages
        from robots.sim.floating import PARK_Q, make_floating

        hw, hand_body = make_floating(hw, config)
        scene = SimScene(hw, config, home_q=PARK_Q, after_reset=hand_body.park, probe=False, round_index=round_index)
        return RoundParts(hw, FloatingStages(config, hw, hand_body, scorer), scene)
    scene = SimScene(hw, config, round_index=round_index)
    contact = SimContactPolicy(hw.controls, scene.oracle.object_body_ids)
    # in the simulator nothing can be damaged: a retreat that cannot be planned moves home unchecked
    stages = RealStages(config, hw, scorer, contact=contact, unplanned_home=unplanned_home)
    return RoundParts(hw, stages, scene)


def unplanned_home(q, home, specs):  # type: ignore[no-untyped-def]
    return joint_move(q, home, specs, min_duration=1.0)


class SimRounds:
    """``parts_for(r)`` of ``cell.experiment.episode.run_rounds``: a fresh simulated cell for every
    round (the previous one closed), the scorer of the first reused."""

    def __init__(self, config: CellConfig, first: SimCell | None = None) -> None:
        self.config = config
        self.current: RoundParts | None = None
        self._scorer: Any = None
        self._first = first  # a cell built already (to find out it is a simulated one)

    def __call__(self, r: int) -> RoundParts:
        self.close()
        hw, self._first = self._first or make_cell(self.config), None
        if not isinstance(hw, SimCell):
            hw.close()
            raise UserError(
                f"backend {self.config.backend!r} drives a real cell: simulated scenes and their ground truth need "
                "the simulator. A real cell needs an operator who sets each round's scene and VERIFY's labels "
                "instead (hardware runs; see docs/hardware.md)"
            )
        try:
            self.current = sim_parts(hw, self.config, self._scorer, round_index=r)
        except BaseException:
            hw.close()
            raise
        self._scorer = self.current.stages.scorer
        return self.current

    def close(self) -> None:
        if self.current is not None:
            self.current.hw.close()
            self.current = None
