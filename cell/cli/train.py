"""`cell train` and `cell evaluate`: the grasp quality networks (paper Sec. IV-B, Table I)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    @app.command("train")
    def train_cmd(
        dataset: Annotated[Path, typer.Option(help="dataset folder (docs/dataset-format.md)")],
        out: Annotated[Path, typer.Option(help="output folder: checkpoint, best.pt, history.csv, accuracy.png")],
        classes: Annotated[int, typer.Option(help="2 or 3")] = 2,
        points: Annotated[int, typer.Option(help="points per crop")] = 1000,
        epochs: Annotated[int, typer.Option()] = 200,
        model: Annotated[str, typer.Option(help="pointnetgpd | pointnet-notnet | gpd3 | gpd12")] = "pointnetgpd",
        dropout: Annotated[bool, typer.Option("--dropout/--no-dropout", help="GPD models only")] = False,
        views: Annotated[str, typer.Option(help="train on single | full | all views")] = "all",
        batch_size: Annotated[int, typer.Option()] = 64,
        lr: Annotated[float, typer.Option(help="Adam learning rate")] = 0.005,
        lr_step: Annotated[int, typer.Option(help="epochs per x0.5 decay; 0 = 15% of the run")] = 0,
        seed: Annotated[int, typer.Option()] = 0,
        threads: Annotated[int, typer.Option(help="torch CPU threads")] = 1,
        max_train: Annotated[int | None, typer.Option(help="cap on training rows (random subset)")] = None,
        max_test: Annotated[int | None, typer.Option(help="cap on test rows scored each epoch")] = None,
        no_augment: Annotated[bool, typer.Option("--no-augment")] = False,
        restart: Annotated[bool, typer.Option("--restart", help="ignore an existing checkpoint")] = False,
        resume: Annotated[
            bool, typer.Option("--resume", help="continue OUT/checkpoint.pt (an error when there is none)")
        ] = False,
        engine: Annotated[str, typer.Option(help="fast | reference (the conv1d step, fp32)")] = "fast",
        precision: Annotated[str, typer.Option(help="auto | fp32 | bf16 (auto: bf16 where the CPU has it)")] = "auto",
        init: Annotated[
            Path | None,
            typer.Option(help="start from this weights file (fine-tuning, e.g. a shipped model), not a random init"),
        ] = None,
        quiet: Annotated[bool, typer.Option("--quiet")] = False,
    ) -> None:
        """Train a grasp quality classifier; resumes from OUT/checkpoint.pt when present."""
        from cell.errors import UserError
        from cell.training.train import CHECKPOINT, TrainOptions, train

        if resume and restart:
            raise UserError("--resume and --restart exclude each other")
        if resume and not (out / CHECKPOINT).is_file():
            raise UserError(f"--resume: {out / CHECKPOINT} does not exist (no run to continue in {out})")

        opts = TrainOptions(
            dataset=str(dataset),
            out=str(out),
            classes=classes,
            points=points,
            epochs=epochs,
            model=model,
            dropout=dropout,
            views=views,
            batch_size=batch_size,
            lr=lr,
            lr_step=lr_step,
            seed=seed,
            threads=threads,
            max_train=max_train,
            max_test=max_test,
            augment=not no_augment,
            progress=not quiet,
            engine=engine,
            precision=precision,
            init=None if init is None else str(init),
        )
        s = train(opts, resume=not restart)
        b = s["best"]
        typer.echo(
            f"best epoch {b['epoch']}: test accuracy {100 * b['test_acc']:.2f}% "
            f"({s['train_rows']} train / {s['test_rows']} test rows, {s['parameters']:,} parameters) -> {s['weights']}"
        )

    @app.command("evaluate")
    def evaluate_cmd(
        dataset: Annotated[Path, typer.Option(help="dataset folder")],
        weights: Annotated[list[Path], typer.Option(help="weights file (repeat for several models)")],
        views: Annotated[str, typer.Option(help="single | full | both")] = "both",
        out: Annotated[
            Path | None,
            typer.Option(help="folder for table1.json/.md (default: next to the first weights, where none is yet)"),
        ] = None,
    ) -> None:
        """Table I: accuracy and best-class precision on the test split, single-view and full."""
        from cell.errors import UserError
        from cell.training.evaluate import evaluate, table_markdown, write_results

        if views not in ("single", "full", "both"):
            raise UserError(f"--views must be single, full or both, got {views!r}")
        vs = ["single", "full"] if views == "both" else [views]
        target = out or Path(weights[0]).parent
        if out is None:  # next to the weights only where no table is yet (the shipped one stays)
            there = [f for f in ("table1.json", "table1.md") if (target / f).exists()]
            if there:
                raise UserError(f"{target} holds {' and '.join(there)} already: give --out for this evaluation")
        res = evaluate(dataset, list(weights), vs)
        typer.echo(table_markdown(res))
        j, md = write_results(res, target)
        typer.echo(f"written {j} and {md}")
