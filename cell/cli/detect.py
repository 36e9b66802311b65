"""`cell detect`: build a simulated scene, capture, perceive, sample (and score) candidates."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from cell.cli.options import ConfigOpt, SetOpt, build_config
from cell.errors import UserError

SCORERS = ("none", "pointnetgpd", "gpd", "antipodal", "random")


def register(app: typer.Typer) -> None:
    @app.command("detect")
    def detect_cmd(
        protocol: Annotated[str, typer.Option(help="scene protocol: pile, packed or single")] = "pile",
        objects: Annotated[int, typer.Option(help="objects in the scene")] = 5,
        seed: Annotated[int, typer.Option(help="scene and sampler seed")] = 0,
        scorer: Annotated[str, typer.Option(help="none, pointnetgpd, gpd, antipodal or random")] = "none",
        json_path: Annotated[Path | None, typer.Option("--json", help="write the candidates here")] = None,
        rerun: Annotated[Path | None, typer.Option("--rerun", help="write cloud + candidates to this .rrd")] = None,
        points: Annotated[bool, typer.Option(help="include each candidate's crop points in the JSON")] = True,
        cloud: Annotated[Path | None, typer.Option("--cloud", help="your own cloud: .ply, .pcd or .npz")] = None,
        depth: Annotated[
            Path | None, typer.Option("--depth", help="your own depth image (.png of depth units, .npy of metres)")
        ] = None,
        intrinsics: Annotated[
            Path | None, typer.Option(help="K.json for --depth: fx, fy, cx, cy, width, height")
        ] = None,
        extrinsics: Annotated[Path | None, typer.Option(help="T.json: the camera's 4x4 pose in the world")] = None,
        frame: Annotated[str | None, typer.Option(help="--cloud's frame: world (z up) or camera (optical)")] = None,
        units: Annotated[str, typer.Option(help="--cloud's units: m, cm or mm")] = "m",
        table_height: Annotated[
            float | None, typer.Option(help="the table's z in the world (m); default: found by RANSAC")
        ] = None,
        crop: Annotated[str | None, typer.Option(help="keep a world box: x0,y0,z0,x1,y1,z1 (m)")] = None,
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """Grasp candidates for a simulated scene (GPG with the paper's support-surface changes), or
        for your own cloud (--cloud) or depth image (--depth): docs/own-cloud.md."""
        import numpy as np

        if scorer not in SCORERS:
            raise UserError(f"unknown scorer {scorer!r}; choose from {', '.join(SCORERS)}")
        for option, path in (("--json", json_path), ("--rerun", rerun)):
            if path is not None and path.is_dir():
                raise UserError(f"{option} {path} is a folder: give the file to write")
        if cloud is not None or depth is not None:
            files = dict(
                cloud=cloud, depth=depth, intrinsics=intrinsics, extrinsics=extrinsics, frame=frame, units=units
            )
            opts = dict(table_height=table_height, crop=crop, scorer=scorer, seed=seed, points=points)
            _own_cloud(build_config(config, set_), files, opts, json_path, rerun)
            return
        if protocol not in ("pile", "packed", "single"):
            raise UserError(f"unknown protocol {protocol!r}; choose from pile, packed, single")
        cfg = build_config(config, set_, **{"scene.protocol": protocol, "scene.objects": objects, "scene.seed": seed})
        from cell.experiment.sim.scenes import build_scene, scene_rng
        from cell.perception.detect import detect, grasp_record
        from cell.perception.work_area import perception_config_for
        from robots.fileio import write_text_atomic
        from robots.sim.backend import make_backend

        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        cell = make_backend(cfg)
        try:
            world = cell.world
            build_scene(world, cfg.scene, scene_rng(cfg.scene.seed))
            timings["scene"] = time.perf_counter() - t0
            t1 = time.perf_counter()
            frames = [cell.camera.capture()] + [c.capture() for c in cell.extra_cameras.values()]
            timings["capture"] = time.perf_counter() - t1
            pcfg = perception_config_for(cfg, world.table_height)
            det = detect(frames, pcfg, cfg, np.random.default_rng(cfg.sampling.seed + cfg.scene.seed))
            timings.update(det.timings)
            if det.ok and scorer != "none" and det.grasps:
                from cell.scoring import make_scorer

                t2 = time.perf_counter()
                scores = make_scorer(scorer, cfg.scoring)(det.grasps, det.perception.cloud)
                for g, s in zip(det.grasps, scores, strict=True):
                    g.score = float(s)
                timings["scoring"] = time.perf_counter() - t2
            objects_seen = [o.name for o in world.objects]
        finally:
            cell.close()
        out = {
            "ok": det.ok,
            "reason": det.perception.reason,
            "protocol": protocol,
            "objects": objects_seen,
            "seed": cfg.scene.seed,
            "scorer": scorer,
            "plane": None
            if det.perception.plane is None
            else {"normal": det.perception.plane.normal.tolist(), "d": det.perception.plane.d},
            "cloud_points": len(det.perception.cloud),
            "stats": det.stats,
            "timings_s": {k: round(v, 5) for k, v in timings.items()},
            "grasps": [grasp_record(g, include_points=points) for g in det.grasps],
        }
        if json_path is not None:
            write_text_atomic(json_path, json.dumps(out))
        if rerun is not None:
            from cell.logging.rerun_log import write_detection

            write_detection(rerun, det, f"cell-detect-{protocol}-{cfg.scene.seed}")
        status = "ok" if det.ok else f"not ok: {det.perception.reason}"
        ms = {k: timings.get(k, 0.0) * 1e3 for k in ("perception", "sampling", "collision", "crop")}
        typer.echo(
            f"{status}; {len(det.grasps)} candidates from {len(det.perception.cloud)} points ("
            + ", ".join(f"{k} {v:.0f} ms" for k, v in ms.items())
            + ")"
        )
        if not det.ok:
            raise typer.Exit(1)


def _floats(text: str, n: int, option: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n:
        raise UserError(f"{option} {text!r}: expected {n} comma-separated numbers")
    return values


def _own_cloud(
    cfg: Any, files: dict[str, Any], opts: dict[str, Any], json_path: Path | None, rerun: Path | None
) -> None:
    """`cell detect --cloud/--depth`: read (``cell.detection.inputs``), detect (``cell.detection.api``),
    write the JSON and the .rrd."""
    from cell.detection.api import detect_grasps
    from cell.detection.inputs import load_input
    from robots.fileio import write_text_atomic

    inp = load_input(**files)
    crop = opts.pop("crop")
    box = None if crop is None else (lambda v: (v[:3], v[3:]))(_floats(crop, 6, "--crop"))
    points = opts.pop("points")
    found = detect_grasps(
        inp.points, frame=inp.frame, units=inp.units, T_world_camera=inp.T_world_camera, colors=inp.colors,
        crop=box, config=cfg, **opts,
    )  # fmt: skip
    out = {"input": str(inp.source), "input_frame": inp.frame, "input_units": inp.units, **found.to_json(points)}
    if json_path is not None:
        write_text_atomic(json_path, json.dumps(out))
    if rerun is not None:
        from cell.logging.rerun_log import write_detection

        write_detection(rerun, found.detection, f"cell-detect-{inp.source.stem}")
    scored = [g.score for g in found.grasps if g.score is not None]
    seen = found.detection.perception.plane is not None
    table = "given" if not found.table_found else "found" if seen else "not found"
    typer.echo(
        ("ok" if found.ok else f"not ok: {found.detection.perception.reason}")
        + f"; {len(found.grasps)} candidates from {len(found.detection.perception.cloud)} object points"
        + (f", best score {max(scored):.3f}" if scored else "")
        + f"; table {table}"
        + (f"; {found.dropped_points} points with a NaN or inf coordinate left out" if found.dropped_points else "")
    )
    if not found.ok:
        raise typer.Exit(1)
