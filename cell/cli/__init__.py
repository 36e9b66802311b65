"""The ``cell`` command line. Each command group lives in its own module and registers itself."""

from __future__ import annotations

import importlib
import sys

import typer

app = typer.Typer(
    name="cell",
    help="PointNetGPD grasping cell: UR5 + Robotiq 2F-85 in PyBullet (or on hardware).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Modules that add commands to ``app`` (each has ``register(app)``); imported lazily at start-up
# so that heavy dependencies load only inside the command that needs them.
_COMMAND_MODULES = (
    "cell.cli.info",
    "cell.cli.scene",
    "cell.cli.detect",
    "cell.cli.dataset",
    "cell.cli.train",
    "cell.cli.run",
    "cell.cli.replay",
    "cell.cli.report",
    "cell.cli.bench",
)

for _name in _COMMAND_MODULES:
    try:
        importlib.import_module(_name).register(app)
    except ModuleNotFoundError as _exc:  # a command group not written yet must not break the rest
        if _exc.name != _name:
            raise


def main() -> None:
    from cell.cli.errors import run_cli

    sys.exit(run_cli(app))
