"""The parts of a hardware run: the operator's scenes, the stages on the HAL, and when to stop."""

from __future__ import annotations

from collections.abc import Callable

from cell.config import CellConfig
from cell.errors import UserError
from cell.experiment.hardware.checks import camera_problems, check_cell, check_config
from cell.experiment.hardware.operator import Operator, OperatorScene, stop_after
from cell.supervisor.stages import RealStages
from robots.hal import CellHardware


def hardware_parts(
    hw: CellHardware, config: CellConfig, operator: Operator
) -> tuple[OperatorScene, RealStages, Callable[[dict[str, object]], str | None]]:
    """(scene, stages, stop_after) after the start checks. The stages have the hardware defaults:
    nothing to toggle for contacts (the controller's force limits hold) and no unplanned move
    home (a home move that cannot be planned ends the round in FAULT, arm stopped, log flushed)."""
    if config.supervisor.hand != "arm":
        raise ValueError(f"supervisor.hand = {config.supervisor.hand!r}: a real cell has an arm")
    stages = RealStages(config, hw, unplanned_home=None)
    check_config(config, stages.kin)
    speed = check_cell(hw, config)
    problems = camera_problems(stages, config)  # not in check_cell: `cell calibrate` finds the pose
    if problems:
        raise UserError("the camera's view is not this cell's:\n  " + "\n  ".join(problems))
    operator.say(
        f"{hw.backend_name}: speed slider {100 * speed:.0f}% x hardware.ur.speed_scaling "
        f"{100 * config.hardware.ur.speed_scaling:.0f}%; labels: VERIFY (no ground truth on hardware)"
    )
    return OperatorScene(hw, config, stages, operator), stages, stop_after(config)
