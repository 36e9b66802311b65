"""`cell replay`: a run's recording in the viewer, its attempt table without one, or an attempt
re-simulated."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Annotated

import typer

from cell.errors import UserError


def register(app: typer.Typer) -> None:
    @app.command("replay")
    def replay(
        target: Annotated[Path, typer.Argument(help="RUN.rrd, or a run folder (its run.rrd)")],
        summary: Annotated[bool, typer.Option("--summary", help="print the attempt table, no viewer")] = False,
        attempt: Annotated[int | None, typer.Option(help="attempt number (with --resim)")] = None,
        round_index: Annotated[int, typer.Option("--round", help="round of that attempt")] = 0,
        resim: Annotated[bool, typer.Option("--resim", help="re-execute the attempt in the simulator")] = False,
        rerun: Annotated[
            Path | None, typer.Option("--rerun", help="with --resim: record it (the scene at every physics step)")
        ] = None,
        screenshots: Annotated[
            Path | None,
            typer.Option("--screenshots", help="PNGs of the recording in the web viewer (headless Chromium) here"),
        ] = None,
    ) -> None:
        """Open a recording in the Rerun viewer, or print its attempts (--summary)."""
        if resim:
            from cell.experiment.sim.resim import resimulate

            if attempt is None:
                raise UserError("--resim needs --attempt K")
            typer.echo(resimulate(target, round_index, attempt, rerun))
            if rerun is not None:
                typer.echo(f"recorded to {rerun}")
            return
        if rerun is not None:
            raise UserError("--rerun records a re-simulation: use it with --resim --attempt K")
        path = target / "run.rrd" if target.is_dir() else target
        if not path.exists():
            hint = f" (a run made with --no-rerun: `cell report {target}` gives its rates from the rows)"
            raise UserError(f"recording {path} does not exist" + (hint if (target / "attempts.jsonl").exists() else ""))
        if summary:
            _print_summary(path)
            return
        if screenshots is not None:
            from cell.replay.webshots import screenshots as shoot

            for p in shoot(path, screenshots):
                typer.echo(p)
            return
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise UserError(f"no display to open the viewer on; use `cell replay {path} --summary`")
        exe = shutil.which("rerun")
        if exe is None:
            raise UserError("the `rerun` viewer executable is not on PATH (pip install rerun-sdk)")
        subprocess.run([exe, str(path)], check=False)


def _print_summary(path: Path) -> None:
    from cell.replay.rrd import RecordingError, format_attempt_table, read_recording

    try:
        contents = read_recording(path)
    except RecordingError as exc:
        if exc.contents is not None:
            typer.echo(f"(partial) {len(exc.contents.attempts)} attempts read before the damage:")
            typer.echo(format_attempt_table(exc.contents.attempts))
        raise UserError(str(exc)) from None
    typer.echo(format_attempt_table(contents.attempts))
    for r in contents.rounds:
        typer.echo(
            f"round {r.get('round_index')}: {r.get('attempts')} attempts, {r.get('successes')} successes, "
            f"{r.get('objects_removed')}/{r.get('objects_placed')} removed, ended {r.get('end_state')} "
            f"({r.get('end_reason')})"
        )
    typer.echo(f"{path}: {path.stat().st_size / 1e6:.2f} MB, {contents.chunks} chunks")
