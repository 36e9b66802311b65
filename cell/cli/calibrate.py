"""`cell calibrate`: the camera's pose in the world from a ChArUco board held by the gripper."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cell.cli.options import ConfigOpt, SetOpt, build_config


def register(app: typer.Typer) -> None:
    @app.command("calibrate")
    def calibrate(
        out: Annotated[Path, typer.Option("--out", help="calibration file to write (JSON, T_world_camera)")],
        poses: Annotated[int | None, typer.Option("--poses", help="poses to show the board at")] = None,
        yes: Annotated[bool, typer.Option("--yes", help="take the board as mounted, ask nothing")] = False,
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """Eye-to-hand calibration: the arm shows the board to the camera at N planned poses; the camera's
        pose is solved, each pose's residual printed, the file written only when good enough."""
        from cell.experiment.calibrate import calibrate_command, format_solution

        cfg = build_config(config, set_, **{"calibration.poses": poses})
        typer.echo(format_solution(calibrate_command(cfg, out, yes=yes), out))
