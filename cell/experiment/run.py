"""What `cell run` does: resolve the config, run the rounds into a run folder (one per scorer when
several are compared; in this process, or as executor units with ``--workers``), print the results;
and `cell run --resume`."""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

from cell.config import CellConfig
from cell.errors import UserError

DEFAULT_EPISODE = {"objects": 3, "rounds": 1, "max_attempts": 5}


def default_out_dir(root: Path = Path("logs")) -> Path:
    return root / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")


def _shipped_scorer(classes: int) -> str:
    """pointnetgpd when its shipped weights exist, else antipodal (said so on the console)."""
    try:
        from cell.scoring.weights import shipped_weights

        shipped_weights(classes)
        return "pointnetgpd"
    except Exception as exc:
        import typer

        typer.echo(f"note: {exc}; using the antipodal scorer", err=True)
        return "antipodal"


def resolve_config(
    *,
    protocol: str | None,
    objects: int | None,
    rounds: int | None,
    seed: int | None,
    scorer: str,
    classes: int | None,
    hand: str | None,
    objects_dir: Path | None,
    gui: bool,
    max_attempts: int | None,
    config: Path | None,
    overrides: list[str] | None,
    object_names: str | None = None,
    object_set: str | None = None,
) -> CellConfig:
    from cell.config import build_config

    fields: dict[str, Any] = {
        "scene.protocol": protocol,
        "scene.objects": objects,
        "scene.seed": seed,
        "scoring.scorer": scorer,
        "scoring.classes": classes,
        "supervisor.hand": hand,
        "supervisor.rounds": rounds,
        "supervisor.max_attempts": max_attempts,
        "sim.gui": True if gui else None,
    }
    if objects_dir is not None:
        if not objects_dir.is_dir():
            raise UserError(f"--objects-dir {objects_dir} is not a folder")
        fields["scene.objects_dir"] = str(objects_dir.resolve())
        fields["scene.object_set"] = "ycb"
    if object_set is not None:
        from robots.sim.objects import LIBRARIES

        fields["scene.object_set" if object_set in LIBRARIES else "scene.named_set"] = object_set
    extra = list(overrides or [])
    if object_names is not None:
        import json

        names = [n.strip() for n in object_names.split(",") if n.strip()]
        if not names:  # an empty list means "draw at random": not what was asked for
            raise UserError(f"--object-names {object_names!r} names no object")
        extra.append(f"scene.object_names={json.dumps(names)}")
    cfg = build_config(config, extra, **fields)
    from cell.scoring.scorers import resolve_precision

    return cfg.model_copy(update={"scoring": resolve_precision(cfg.scoring)})  # the config says which


def scorer_variant(name: str, classes: int | None) -> tuple[str, int | None]:
    """A ``--scorer`` list entry -> (scorer, classes): ``pointnetgpd-2`` / ``pointnetgpd-3`` pick the
    class count, so one command compares both models; other names take ``--classes``."""
    from cell.scoring.scorers import SCORER_NAMES

    base, _, suffix = name.partition("-")
    if base == "pointnetgpd" and suffix in ("2", "3"):
        return base, int(suffix)
    if name not in SCORER_NAMES:
        raise UserError(
            f"unknown scorer {name!r} (expected one of {', '.join(SCORER_NAMES)}, pointnetgpd-2, pointnetgpd-3)"
        )
    return name, classes


def run_command(
    *,
    protocol: str | None,
    objects: int | None,
    rounds: int | None,
    seed: int | None,
    scorer: str | None,
    classes: int | None,
    hand: str | None,
    objects_dir: Path | None,
    out: Path | None,
    gui: bool,
    max_attempts: int | None,
    rerun: bool,
    config: Path | None,
    overrides: list[str] | None,
    object_names: str | None = None,
    object_set: str | None = None,
    workers: int = 1,
    executor: str | None = None,
    address: str | None = None,
    yes: bool = False,
    viewer: bool = False,
    viewer_url: str | None = None,
) -> None:
    from cell.config.scoring import ScoringConfig

    default_episode = all(v is None for v in (objects, rounds, scorer, max_attempts, config)) and not overrides
    if default_episode:
        objects, rounds, max_attempts = (DEFAULT_EPISODE[k] for k in ("objects", "rounds", "max_attempts"))
    default_classes = classes or ScoringConfig().classes
    names = [s.strip() for s in (scorer or "").split(",") if s.strip()]
    if scorer is not None and not names:
        raise UserError(f"--scorer {scorer!r} names no scorer")
    names = names or [_shipped_scorer(default_classes)]
    variants = {n: scorer_variant(n, classes) for n in names}  # checks every name before anything runs
    if hand not in (None, "arm", "floating"):
        raise UserError(f"--hand {hand!r}: expected arm or floating")
    out = out or default_out_dir()
    if (out / "attempts.jsonl").exists() or any((out / n / "attempts.jsonl").exists() for n in names):
        raise UserError(f"{out} already holds a run; choose another --out, or finish it with --resume {out}")
    configs: dict[str, CellConfig] = {}
    for n in names:
        base, n_classes = variants[n]
        configs[n] = resolve_config(
            protocol=protocol,
            objects=objects,
            rounds=rounds,
            seed=seed,
            scorer=base,
            classes=n_classes,
            hand=hand,
            objects_dir=objects_dir,
            gui=gui,
            max_attempts=max_attempts,
            config=config,
            overrides=overrides,
            object_names=object_names,
            object_set=object_set,
        )
        if not rerun:  # kept in config.toml: a resume records nothing either
            configs[n] = _without_recording(configs[n])
    if len(names) > 1:  # every scorer's config up front, so `--resume` can finish the comparison
        from cell.config import config_to_toml
        from cell.experiment.runfolder import CONFIG
        from robots.fileio import write_text_atomic

        for n, cfg in configs.items():
            (out / n).mkdir(parents=True, exist_ok=True)
            write_text_atomic(out / n / CONFIG, config_to_toml(cfg))
    from cell.experiment.live import viewer_address

    parallel = workers > 1 or executor is not None
    live, note = viewer_address(viewer, viewer_url, out / "run.rrd", 2 if parallel else 1, recorded=rerun)
    if note:
        import typer

        typer.echo(note, err=True)
    summaries: dict[str, dict[str, Any]] = {}
    try:
        for n, cfg in configs.items():
            folder = out / n if len(names) > 1 else out
            if workers > 1 or executor is not None:  # rounds as cell.executor units (cell.experiment.parallel)
                from cell.experiment.parallel import run_parallel

                summaries[n] = run_parallel(
                    cfg, folder, workers=workers, executor=executor, address=address, rerun=rerun
                )
            else:
                from cell.experiment.inprocess import run_one

                summaries[n] = run_one(cfg, folder, rerun=rerun, yes=yes, viewer=live)
    except KeyboardInterrupt:  # Ctrl-C, SIGTERM: say what is kept and how to finish it
        if (out / "config.toml").is_file() or any(out.glob("*/config.toml")):
            import typer

            kept = f"the rows written so far are kept in {out}; finish the run with: cell run --resume {out}"
            typer.echo("\n" + kept, err=True)
        raise
    _print_results(summaries)
    _raise_if_stopped_by_fault(summaries)


def _without_recording(cfg: CellConfig) -> CellConfig:
    rec = cfg.supervisor.rerun.model_copy(update={"enabled": False})
    return cfg.model_copy(update={"supervisor": cfg.supervisor.model_copy(update={"rerun": rec})})


def _raise_if_stopped_by_fault(summaries: dict[str, dict[str, Any]]) -> None:
    """A hardware run that stopped at a FAULT exits non-zero, saying what is kept and how to go on."""
    for s in summaries.values():
        rows = s.get("per_round") or []
        if s.get("stopped") and rows and rows[-1].get("end_state") == "FAULT":
            folder = s.get("run_folder")
            raise UserError(
                f"the run stopped: {s['stopped']}. Everything written so far is kept in {folder}; "
                f"once the cause is cleared: cell run --resume {folder}"
            )


def _print_results(summaries: dict[str, dict[str, Any]]) -> None:
    import typer

    from cell.experiment.report import overall_table

    typer.echo(overall_table(summaries))
    for n, s in summaries.items():
        size = s.get("rrd_bytes_per_attempt")
        static = s.get("rrd_bytes_static") or 0
        typer.echo(
            f"{n}: run folder {s['run_folder']}"
            + (f"; recording {size / 1e6:.2f} MB per attempt + {static / 1e6:.2f} MB robot model" if size else "")
        )


def resume_command(
    out: Path,
    *,
    rounds: int | None,
    workers: int,
    executor: str | None,
    address: str | None,
    rerun: bool,
    conflicting: list[str],
    yes: bool = False,
) -> None:
    """Finish the run(s) in ``out`` (``cell.experiment.resume``): the rounds not yet in rounds.csv.
    A simulated run's rounds run as executor units (a fresh world each); a hardware run's in this
    process, on the one cell."""
    from functools import partial

    import typer

    from cell.experiment import resume as R
    from cell.experiment.inprocess import run_one
    from cell.experiment.parallel import RECORDINGS, round_key, run_parallel
    from cell.experiment.runfolder import RECORDING
    from cell.experiment.spool import SPOOL

    if conflicting:
        raise UserError(
            f"--resume {out} runs with the folder's own config.toml; drop {', '.join(conflicting)} "
            "(only --rounds, --workers, --executor, --address and --no-rerun go with --resume)"
        )
    folders = R.run_folders(out)
    plans = [R.prepare(f, rounds) for f in folders]
    summaries: dict[str, dict[str, Any]] = {}
    for plan in plans:
        started = partial(R.record, plan)  # logged once it runs: a refused start is no resume
        n = plan.config.supervisor.rounds
        typer.echo(
            f"{plan.folder}: {len(plan.done)} of {n} rounds done"
            + (f", {len(plan.spooled)} more finished in {SPOOL}/ (taken in, not run again)" * bool(plan.spooled))
            + (f", {plan.dropped_attempts} attempt rows of an unfinished round dropped" * bool(plan.dropped_attempts))
            + f"; running {len(plan.todo)}"
        )
        name = plan.folder.name if len(plans) > 1 else plan.config.scoring.scorer
        # --no-rerun is the config's supervisor.rerun.enabled = false; a folder written before that
        # was kept has attempts but no recording
        recorded = plan.config.supervisor.rerun.enabled and (
            (plan.folder / RECORDING).exists() or (plan.folder / RECORDINGS).is_dir() or not plan.done
        )
        hw = _real_cell(plan.config)
        if hw is not None:
            if workers > 1 or executor is not None:
                hw.close()
                raise UserError(f"{plan.folder} ran on a real cell: resume it without --workers / --executor")
            # run.rrd holds the rounds before the cut: the resumed ones get their own recording;
            # none when no round is left (a recording on run.rrd would replace the run's)
            record = rerun and recorded and bool(plan.todo)
            rec = f"{RECORDINGS}/from-{round_key(plan.todo[0])}.rrd" if plan.todo else None
            summaries[name] = run_one(
                plan.config,
                plan.folder,
                rerun=record,
                hw=hw,
                done=plan.done,
                yes=yes,
                recording=rec,
                resume=True,
                on_start=started,
            )
            if record:  # one file per run: the resumed part merged into run.rrd
                from cell.experiment.recording_merge import merge_round_recordings

                summaries[name].update(merge_round_recordings(plan.folder))
            continue
        summaries[name] = run_parallel(
            plan.config,
            plan.folder,
            workers=workers,
            executor=executor,
            address=address,
            rerun=rerun and recorded,
            done=plan.done,
            on_start=started,
        )
    _print_results(summaries)
    _raise_if_stopped_by_fault(summaries)


def _real_cell(config: CellConfig) -> Any:
    """The config's cell when it is a real one (connected, for the resumed rounds), else None."""
    from robots.registry import make_cell
    from robots.sim.backend import SimCell

    hw = make_cell(config)
    if isinstance(hw, SimCell):
        hw.close()
        return None
    return hw
