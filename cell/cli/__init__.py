"""The ``cell`` command line. Each command group lives in its own module and registers itself."""

from __future__ import annotations

import sys

import typer

from cell.cli import bench, calibrate, dataset, detect, info, replay, report, run, scene, train

app = typer.Typer(
    name="cell",
    help="PointNetGPD grasping cell: UR5 + Robotiq 2F-85 in PyBullet (or on hardware).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Each command group adds its commands to ``app`` (``register(app)``); heavy dependencies load only
# inside the command that needs them.
for _group in (info, scene, detect, dataset, train, run, calibrate, replay, report, bench):
    _group.register(app)


def main() -> None:
    from cell.cli.exits import run_cli

    sys.exit(run_cli(app))
