"""`cell dataset generate` and `cell dataset stats`: the grasp dataset of paper Section IV-A."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from cell.errors import UserError


def _load_cfg(config: Path | None, overrides: list[str] | None, fields: dict[str, Any]) -> Any:
    """DatasetConfig from an optional TOML file (top level or a [dataset] table), --set
    overrides (dataset fields, e.g. views=6 or dataset.views=6) and the explicit options."""
    import tomllib

    from pydantic import ValidationError

    from cell.config import apply_overrides
    from cell.config.dataset import DatasetConfig

    data: dict[str, Any] = {}
    if config is not None:
        if not config.is_file():
            raise UserError(f"config file {config} does not exist")
        try:
            raw = tomllib.loads(config.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise UserError(f"config file {config} is not valid TOML: {exc}") from None
        data = raw.get("dataset", raw)
    sets = [s.removeprefix("dataset.") for s in overrides or []]
    apply_overrides(data, sets)
    data.update({k: v for k, v in fields.items() if v is not None})
    try:
        return DatasetConfig.model_validate(data)
    except ValidationError as exc:
        lines = [f"invalid dataset configuration ({config or 'defaults'}):"]
        for e in exc.errors():
            lines.append(f"  {'.'.join(str(p) for p in e['loc'])} = {e.get('input')!r}: {e['msg']}")
        raise UserError("\n".join(lines)) from None


def _stats_text(man: dict[str, Any]) -> str:
    lines = [
        f"format {man['format_version']}, seed {man['seed']}, {len(man['objects'])} objects, "
        f"{len(man['shards'])} shards, {len(man['skipped'])} skipped"
    ]
    levels = man["q_fc_levels"]
    for split in ("train", "test"):
        c = man["counts"][split]
        lines.append(f"{split}: {c['objects']} objects, {c['grasps']} grasps, {c['rows']} rows")
        for kind in ("single", "full"):
            k = c[kind]
            lv = "  ".join(f"{name}:{k['q_fc_level'][name]}" for name in levels)
            lines.append(f"  {kind:6s} gamma {lv}")
            lines.append(f"  {'':6s} 2-class {k['class2']}  3-class {k['class3']}")
    for s in man["skipped"]:
        lines.append(f"skipped {s['library']}/{s['name']}: {s['status']} ({s['reason']})")
    return "\n".join(lines)


def register(app: typer.Typer) -> None:
    sub = typer.Typer(
        help="Grasp dataset with friction-sweep and GWS scores (paper Section IV-A).", no_args_is_help=True
    )
    app.add_typer(sub, name="dataset")

    @sub.command("generate")
    def generate_cmd(
        out: Annotated[Path, typer.Option("--out", help="dataset folder (created; resumed if interrupted)")],
        objects_dir: Annotated[
            Path | None, typer.Option("--objects-dir", help="YCB-layout folder (<name>.urdf files)")
        ] = None,
        object_set: Annotated[
            list[str] | None,
            typer.Option("--object-set", help="primitives, procedural or ycb (repeatable; ycb with --objects-dir)"),
        ] = None,
        grasps_per_object: Annotated[int | None, typer.Option("--grasps-per-object")] = None,
        views: Annotated[int | None, typer.Option("--views", help="camera views per object")] = None,
        workers: Annotated[int, typer.Option("--workers", min=1, help="parallel workers (objects in parallel)")] = 1,
        executor: Annotated[
            str | None, typer.Option("--executor", help="local (processes, default with --workers > 1) or ray")
        ] = None,
        address: Annotated[
            str | None, typer.Option("--address", help="Ray head HEAD:6379 (with --executor ray; default: local Ray)")
        ] = None,
        seed: Annotated[int, typer.Option("--seed")] = 0,
        max_objects: Annotated[int | None, typer.Option("--max-objects", help="first N objects per set")] = None,
        config: Annotated[Path | None, typer.Option("--config", "-c", help="TOML with DatasetConfig fields")] = None,
        set_: Annotated[list[str] | None, typer.Option("--set", help="override a field, e.g. --set views=6")] = None,
        quiet: Annotated[bool, typer.Option("--quiet", help="no progress bar")] = False,
    ) -> None:
        """Sample, score and render grasps for every object into sharded files + manifest."""
        from cell.dataset.generate import generate

        sets = object_set or (["ycb"] if objects_dir is not None else None)
        cfg = _load_cfg(
            config,
            set_,
            {
                "object_sets": sets,
                "objects_dir": str(objects_dir) if objects_dir is not None else None,
                "grasps_per_object": grasps_per_object,
                "views": views,
                "max_objects": max_objects,
            },
        )
        from cell.executor import ExecutorError

        if executor not in (None, "local", "ray"):
            raise UserError(f"--executor {executor!r}: expected local or ray")
        if address is not None and executor != "ray":
            raise UserError("--address names a Ray cluster: use it with --executor ray")
        try:
            man = generate(cfg, out, seed=seed, workers=workers, executor=executor, address=address, progress=not quiet)
        except ExecutorError as exc:
            raise UserError(str(exc)) from None
        tr, te = man["counts"]["train"], man["counts"]["test"]
        typer.echo(
            f"{out}: {tr['rows']} train rows ({tr['objects']} objects), {te['rows']} test rows "
            f"({te['objects']} objects), {len(man['skipped'])} objects skipped"
        )
        for split, c in (("test", te), ("train", tr)):
            if c["rows"] == 0 and (split == "train" or cfg.test_fraction > 0 or cfg.test_objects):
                drawn = [f"{o['library']}/{o['name']}" for o in man["objects"] if o["split"] == split]
                typer.echo(
                    f"warning: the {split} split has no rows"
                    + (f" (its objects were skipped: {', '.join(drawn)})" if drawn else "")
                    + f"; `cell train` would have nothing to {'test' if split == 'test' else 'fit'} on",
                    err=True,
                )

    @sub.command("stats")
    def stats_cmd(
        dataset_dir: Annotated[Path, typer.Argument(help="dataset folder")],
        as_json: Annotated[bool, typer.Option("--json", help="print the counts as JSON")] = False,
    ) -> None:
        """Counts per split, view kind, Q_fc level and class; skipped objects and why."""
        from cell.dataset.store import read_manifest

        man = read_manifest(dataset_dir)
        if as_json:
            keys = ("format_version", "seed", "counts", "q_fc_levels", "skipped", "thresholds", "software")
            out = {k: man[k] for k in keys}
            out["skipped_counts"] = {
                st: sum(1 for x in man["skipped"] if x["status"] == st) for st in {x["status"] for x in man["skipped"]}
            }
            out["objects"] = [{k: o[k] for k in ("name", "library", "split", "status", "rows")} for o in man["objects"]]
            typer.echo(json.dumps(out, indent=1))
        else:
            typer.echo(_stats_text(man))
