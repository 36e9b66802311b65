"""What `cell calibrate` does: open the cell, have the board mounted (by the operator, or on the
virtual cell by its stand-in), run the calibration (``cell.experiment.hardware.calibrate``) and
print the residual of every pose."""

from __future__ import annotations

import sys
from pathlib import Path

from cell.config import CellConfig
from cell.errors import UserError
from cell.experiment.hardware import calibration as C


def calibrate_command(config: CellConfig, out: Path, *, yes: bool = False) -> C.Solution:
    from cell.experiment.hardware.calibrate import calibrate, calibration_config
    from cell.experiment.hardware.checks import check_cell, check_config, drives_hardware
    from cell.experiment.hardware.operator import TerminalOperator
    from cell.experiment.sim.virtual import VirtualOperator, virtual_cell_of
    from cell.planning.kinematics import kinematics_from_config
    from robots.registry import make_cell
    from robots.sim.backend import SimCell

    config = calibration_config(config)
    if drives_hardware(config):  # before anything connects
        check_config(config, kinematics_from_config(config))
    hw = make_cell(config)
    try:
        if isinstance(hw, SimCell):
            raise UserError(
                f"backend {config.backend!r} is a simulated cell: its camera's pose is camera.eye/target, nothing "
                "to calibrate (the virtual cell, hardware.drivers = 'robots.virtual:drivers', shows the procedure)"
            )
        # the start checks of a hardware run: the cell's measured geometry set, the arm not
        # stopped, a speed the timeouts cover (calibration is the first thing a new cell runs)
        check_cell(hw, config)
        virtual = virtual_cell_of(hw)
        operator = VirtualOperator(virtual, config) if virtual is not None else TerminalOperator(yes=yes)

        def say(text: str) -> None:
            print(text, file=sys.stderr, flush=True)

        sol = calibrate(hw, config, out, operator, say)
    finally:
        hw.close()
    return sol


def format_solution(sol: C.Solution, out: Path) -> str:
    t = sol.T_world_camera[:3, 3]
    lines = [
        f"T_world_camera: position ({t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}) m",
        f"residual per pose: max {max(sol.residual_px):.2f} px / {max(map(abs, sol.along_mm)):.1f} mm along the "
        f"line of sight ({min(sol.distance_m):.2f}-{max(sol.distance_m):.2f} m) / {max(sol.across_mm):.1f} mm "
        f"across it, mean {sum(sol.residual_px) / len(sol.residual_px):.2f} px over {len(sol.residual_px)} poses",
        f"written to {out}; use it with: --set hardware.realsense.extrinsics_file={str(out)!r}",
    ]
    return "\n".join(lines)
