"""`cell bench NAME`: benchmarks that print a table (speed is measured here, never in tests)."""

from __future__ import annotations

import importlib

import typer

from cell.errors import UserError

BENCHES = {
    "sim": "scene build + settle, camera frames (TinyRenderer / EGL), physics steps per second",
    "detect": "frame -> grasp candidates: cloud processing, sampling, collision filtering",
    "score": "candidates per second: naive PyTorch vs the optimised inference path",
    "decision": "frame -> planned grasp per stage (render excluded): today's path and the new one, with floors",
    "plan": "IK + path + TOPP-RA time per grasp and the share of plannable candidates",
    "train": "training samples per second: today's step vs the fast one (fp32, bf16), against the FLOP floor",
    "dataset": "grasps scored per second per core, clouds rendered per second",
    "scale": "rounds per hour and dataset grasps per hour at 1 and 2 workers; cluster estimates",
    "hardware": "UR driver: pre-motion check time per trajectory, servoJ loop period vs the control rate (fake)",
}


def register(app: typer.Typer) -> None:
    @app.command("bench")
    def bench(name: str = typer.Argument(..., help="one of: " + ", ".join(BENCHES))) -> None:
        """Run a benchmark and print its table."""
        if name not in BENCHES:
            raise UserError(f"unknown benchmark {name!r}; choose from {', '.join(BENCHES)}")
        try:
            module = importlib.import_module(f"cell.bench.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"cell.bench.{name}":
                raise UserError(f"benchmark {name!r} is not implemented yet") from None
            raise
        typer.echo(module.run())
