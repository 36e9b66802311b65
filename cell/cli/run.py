"""`cell fsm` (the supervisor's state table) and `cell run` (clutter-removal episodes)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cell.cli.options import ConfigOpt, SetOpt


def register(app: typer.Typer) -> None:
    @app.command("fsm")
    def fsm(dot: Annotated[bool, typer.Option("--dot", help="print Graphviz dot instead")] = False) -> None:
        """Print the supervisor's table: state -> outcome -> next state."""
        from cell.supervisor.states import format_table, to_dot

        typer.echo(to_dot() if dot else format_table())

    @app.command("run")
    def run(
        protocol: Annotated[
            str | None, typer.Option(help="pile | packed | single (default: the config's, pile)")
        ] = None,
        objects: Annotated[int | None, typer.Option(help="objects per round")] = None,
        rounds: Annotated[int | None, typer.Option(help="rounds (scenes)")] = None,
        seed: Annotated[int | None, typer.Option(help="seed of the first scene")] = None,
        scorer: Annotated[
            str | None,
            typer.Option(help="scorer name (pointnetgpd[-2|-3], gpd, antipodal, random), or a comma list to compare"),
        ] = None,
        classes: Annotated[int | None, typer.Option(help="2 or 3 (pointnetgpd)")] = None,
        hand: Annotated[str | None, typer.Option(help="arm | floating")] = None,
        objects_dir: Annotated[Path | None, typer.Option(help="object folder (e.g. YCB)")] = None,
        object_names: Annotated[
            str | None, typer.Option(help="comma list of objects (single: each in turn, one per round)")
        ] = None,
        object_set: Annotated[
            str | None,
            typer.Option(help="object library (procedural | primitives | ycb) or a named set (ycb-train, ...)"),
        ] = None,
        out: Annotated[Path | None, typer.Option(help="run folder (default logs/<timestamp>)")] = None,
        gui: Annotated[bool, typer.Option(help="PyBullet GUI")] = False,
        max_attempts: Annotated[int | None, typer.Option(help="attempts per round")] = None,
        no_rerun: Annotated[bool, typer.Option("--no-rerun", help="do not write run.rrd")] = False,
        viewer: Annotated[
            bool, typer.Option("--viewer", help="watch the run live: spawn a Rerun viewer (needs a display)")
        ] = False,
        viewer_url: Annotated[
            str | None,
            typer.Option(
                "--viewer-url", help="stream the recording live to a running viewer, rerun+http://HOST:PORT/proxy"
            ),
        ] = None,
        workers: Annotated[int, typer.Option("--workers", min=1, help="rounds run in parallel")] = 1,
        executor: Annotated[str | None, typer.Option("--executor", help="local (default) or ray")] = None,
        address: Annotated[str | None, typer.Option("--address", help="Ray head HEAD:6379")] = None,
        backend: Annotated[
            str | None, typer.Option("--backend", help="cell backend by name (see `cell backends`)")
        ] = None,
        resume: Annotated[
            Path | None,
            typer.Option("--resume", help="finish the run in this folder (its config; --rounds may add rounds)"),
        ] = None,
        yes: Annotated[
            bool, typer.Option("--yes", help="hardware: take each round's scene as set, ask nothing (scripts)")
        ] = False,
        reset: Annotated[
            str | None,
            typer.Option(
                "--reset",
                help="hardware: each-round (the operator sets every round's scene) | none (set once, "
                "keep picking until the area is clear)",
            ),
        ] = None,
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """Run clutter-removal rounds and write a run folder (attempts, rounds, summary, Rerun log)."""
        from cell.experiment.run import resume_command, run_command

        if resume is not None:
            given = {
                "--protocol": protocol,
                "--objects": objects,
                "--seed": seed,
                "--scorer": scorer,
                "--classes": classes,
                "--hand": hand,
                "--objects-dir": objects_dir,
                "--object-names": object_names,
                "--object-set": object_set,
                "--out": out,
                "--gui": gui or None,
                "--max-attempts": max_attempts,
                "--backend": backend,
                "--reset": reset,
                "--config": config,
                "--set": set_ or None,
                "--viewer": viewer or None,
                "--viewer-url": viewer_url,
            }
            resume_command(
                resume,
                rounds=rounds,
                workers=workers,
                executor=executor,
                address=address,
                rerun=not no_rerun,
                conflicting=[k for k, v in given.items() if v is not None],
                yes=yes,
            )
            return
        run_command(
            protocol=protocol,
            objects=objects,
            rounds=rounds,
            seed=seed,
            scorer=scorer,
            classes=classes,
            hand=hand,
            objects_dir=objects_dir,
            object_names=object_names,
            object_set=object_set,
            out=out,
            gui=gui,
            max_attempts=max_attempts,
            rerun=not no_rerun,
            config=config,
            overrides=list(set_ or []) + ([f"backend={backend}"] if backend else []) + _reset_override(reset),
            workers=workers,
            executor=executor,
            address=address,
            yes=yes,
            viewer=viewer,
            viewer_url=viewer_url,
        )


def _reset_override(reset: str | None) -> list[str]:
    if reset is None:
        return []
    if reset not in ("each-round", "none"):
        from cell.errors import UserError

        raise UserError(f"--reset {reset!r}: expected each-round or none")
    return [f'scene.reset="{reset.replace("-", "_")}"']
