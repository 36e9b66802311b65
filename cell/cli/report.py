"""`cell report`: success and declutter rates recomputed from run folders, side by side."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    @app.command("report")
    def report_cmd(
        runs: Annotated[list[Path], typer.Argument(help="run folders, or folders of runs (cell run --scorer a,b)")],
        per_object: Annotated[bool, typer.Option("--per-object", help="also GSR per object (Table II layout)")] = False,
        markdown: Annotated[bool, typer.Option("--markdown", help="Markdown tables")] = False,
        ends: Annotated[bool, typer.Option("--ends", help="also how the rounds ended (rule, fault type)")] = False,
        failures: Annotated[
            bool,
            typer.Option("--failures", help="also why attempts failed: counts per class, per run and per object"),
        ] = False,
        footprints: Annotated[
            bool,
            typer.Option(
                "--footprints",
                help="also each object's attempts by how wide it lay seen from above (the narrowest width "
                "of its footprint) against the gripper's opening",
            ),
        ] = False,
        plots: Annotated[
            Path | None,
            typer.Option("--plots", help="also write PNG charts here (rates with 95% intervals, per object, ...)"),
        ] = None,
        sets: Annotated[
            int | None,
            typer.Option(
                "--sets",
                help="from single-object runs (one per scorer): two sets of K objects grasped by every "
                "scorer, easiest first (the paper's Set 1 / Set 2)",
            ),
        ] = None,
    ) -> None:
        """GSR, DR and decision time of runs, recomputed from their attempts.jsonl and rounds.csv."""
        from cell.experiment.report import report

        typer.echo(
            report(
                list(runs),
                per_object=per_object,
                markdown=markdown,
                sets=sets,
                ends=ends,
                plots=plots,
                failures=failures,
                footprints=footprints,
            )
        )
