"""The simulated cell of one run: its scene provider (with the ground-truth oracle) and the stages
the supervisor drives it with (arm or floating hand)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from cell.experiment.sim.contact import SimContactPolicy
from cell.experiment.sim.scene import SimScene
from cell.supervisor.stages import RealStages
from robots.sim.scripted import joint_move

if TYPE_CHECKING:
    from cell.config import CellConfig
    from robots.sim.backend import SimCell


def sim_parts(hw: SimCell, config: CellConfig) -> tuple[SimCell, SimScene, RealStages]:
    """(cell, scene, stages) for ``supervisor.hand`` = arm or floating."""
    if config.supervisor.hand == "floating":
        from cell.experiment.sim.floating import FloatingStages
        from robots.sim.floating import PARK_Q, make_floating

        hw, hand_body = make_floating(hw, config)
        scene = SimScene(hw, config, home_q=PARK_Q, after_reset=hand_body.park)
        return hw, scene, FloatingStages(config, hw, hand_body)
    scene = SimScene(hw, config)
    contact = SimContactPolicy(hw.controls, scene.oracle.object_body_ids)
    # in the simulator nothing can be damaged: a retreat that cannot be planned moves home unchecked
    return hw, scene, RealStages(config, hw, contact=contact, unplanned_home=unplanned_home)


def unplanned_home(q, home, specs):  # type: ignore[no-untyped-def]
    return joint_move(q, home, specs, min_duration=1.0)
