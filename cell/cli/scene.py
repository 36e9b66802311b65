"""`cell scene`: build and settle a simulated scene, write its camera images and a JSON summary."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cell.cli.options import ConfigOpt, SetOpt, build_config
from cell.errors import UserError
from robots.fileio import atomic_path


def _write_png_atomic(path: Path, image) -> None:  # type: ignore[no-untyped-def]
    from PIL import Image

    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(image).save(tmp, format="PNG")


def depth_path_for(image: Path) -> Path:
    return image.with_name(f"{image.stem}_depth{image.suffix or '.png'}")


def register(app: typer.Typer) -> None:
    @app.command("scene")
    def scene(
        protocol: Annotated[str | None, typer.Option(help="pile | packed | single")] = None,
        objects: Annotated[int | None, typer.Option(help="number of objects")] = None,
        seed: Annotated[int | None, typer.Option(help="scene seed")] = None,
        object_set: Annotated[str | None, typer.Option(help="procedural | primitives | ycb")] = None,
        objects_dir: Annotated[Path | None, typer.Option(help="folder of <name>.urdf files (ycb)")] = None,
        image: Annotated[Path | None, typer.Option(help="RGB PNG to write (depth goes to <stem>_depth.png)")] = None,
        json_out: Annotated[
            Path | None, typer.Option("--json", help="JSON with each object's name, pose, AABB")
        ] = None,
        gui: Annotated[bool, typer.Option("--gui", help="open the PyBullet window (needs a display)")] = False,
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """Build and settle a scene in the simulated cell; write camera RGB/depth PNGs and JSON."""
        import json

        import numpy as np

        from cell.experiment.sim.scenes import build_scene, describe_scene, scene_rng
        from robots.fileio import write_text_atomic
        from robots.sim.camera import SimCamera
        from robots.sim.world import SimWorld

        fields: dict[str, object] = {
            "scene.protocol": protocol,
            "scene.objects": objects,
            "scene.seed": seed,
            "scene.object_set": object_set,
            "scene.objects_dir": objects_dir,
        }
        if gui:
            fields["sim.gui"] = True
        cfg = build_config(config, set_, **fields)
        for out in (image, json_out):
            if out is not None and out.exists() and out.is_dir():
                raise UserError(f"output {out} is a folder, expected a file path")
        world = SimWorld(cfg)
        try:
            build_scene(world, cfg.scene, scene_rng(cfg.scene.seed))
            summary = describe_scene(world)
            summary.update({"protocol": cfg.scene.protocol, "seed": cfg.scene.seed, "object_set": cfg.scene.object_set})
            if image is not None:
                frame = SimCamera(world, cfg.camera).capture()
                _write_png_atomic(image, frame.rgb)
                depth_mm = np.clip(np.round(frame.depth * 1000.0), 0, 65535).astype(np.uint16)
                _write_png_atomic(depth_path_for(image), depth_mm)
                summary["camera"] = {
                    "name": frame.camera_name,
                    "K": frame.intrinsics.K.tolist(),
                    "T_world_camera": frame.T_world_camera.tolist(),
                    "depth_png_units": "mm (uint16, 0 = no return)",
                    "rgb": str(image),
                    "depth": str(depth_path_for(image)),
                }
            if json_out is not None:
                write_text_atomic(json_out, json.dumps(summary, indent=2) + "\n")
            for o in summary["objects"]:  # type: ignore[union-attr]
                pos = ", ".join(f"{v:+.3f}" for v in o["position"])
                typer.echo(f"{o['name']:24s} at ({pos})")
            if gui:
                typer.echo("GUI open; press Ctrl-C to quit")
                while True:
                    world.step(1)
        finally:
            world.close()
