"""`cell bench sim`: world build, scene build + settle, camera frames (TinyRenderer / EGL),
physics steps per second, snapshot restore. Medians over a few repeats (wall-clock)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

from cell.config import CellConfig, SceneConfig


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000.0 * statistics.median(times)


def run(repeats: int = 5) -> str:
    from cell.experiment.sim.scenes import build_scene, scene_rng
    from robots.errors import HardwareError
    from robots.sim.camera import SimCamera
    from robots.sim.world import SimWorld

    rows: list[tuple[str, str, str]] = []
    cfg = CellConfig()
    worlds: list[SimWorld] = []

    def build_world() -> None:
        worlds.append(SimWorld(cfg))

    rows.append(("world build (UR5 + 2F-85, table, bin)", f"{_median_ms(build_world, 3):.0f}", "ms"))
    for w in worlds[1:]:
        w.close()
    world = worlds[0]
    sim_s = {}
    for protocol, obj_set, n in (("pile", "procedural", 5), ("packed", "primitives", 5), ("pile", "procedural", 10)):

        def build(protocol: str = protocol, obj_set: str = obj_set, n: int = n, seeds: list[int] = [0]) -> None:  # noqa: B006
            seeds[0] += 1  # a new seed per repeat (the default list is the counter)
            world.clear_objects()
            build_scene(world, SceneConfig(protocol=protocol, object_set=obj_set, objects=n), scene_rng(seeds[0]))

        t0 = world.time
        ms = _median_ms(build, 3)
        sim_s[protocol] = (world.time - t0) / 3
        rows.append(
            (f"scene {protocol} {n} x {obj_set} (build + settle, {sim_s[protocol]:.1f} s sim)", f"{ms:.0f}", "ms")
        )
    # world now holds a settled 10-object pile
    steps = 1000
    for label in ("just settled", "at rest, asleep"):
        t = time.perf_counter()
        world.step(steps)
        rate = steps / (time.perf_counter() - t)
        rows.append((f"physics steps/s (240 Hz, UR5 + 10-object pile, {label})", f"{rate:.0f}", "steps/s"))
    sid = world.snapshot()
    rows.append(("snapshot restore", f"{_median_ms(lambda: world.restore(sid), 20):.2f}", "ms"))
    rows.append(_pick_row(world))
    cam = SimCamera(world, cfg.camera)
    cam.capture()
    rows.append(("camera 640x480 TinyRenderer", f"{_median_ms(cam.capture, repeats):.0f}", "ms"))
    rows.append(("camera 640x480 TinyRenderer + seg. mask", f"{_median_ms(cam.capture_with_mask, repeats):.0f}", "ms"))
    world.close()
    try:
        egl_world = SimWorld(CellConfig.model_validate({"sim": {"renderer": "egl"}}))
    except HardwareError as exc:
        rows.append(("camera 640x480 EGL", "n/a", str(exc)[:40]))
    else:
        build_scene(egl_world, SceneConfig(protocol="pile", objects=10), scene_rng(0))
        ecam = SimCamera(egl_world, cfg.camera)
        ecam.capture()
        rows.append(("camera 640x480 EGL", f"{_median_ms(ecam.capture, repeats):.0f}", "ms"))
        rows.append(("camera 640x480 EGL + seg. mask", f"{_median_ms(ecam.capture_with_mask, repeats):.0f}", "ms"))
        egl_world.close()
    width = max(len(r[0]) for r in rows)
    lines = [f"{'sim benchmark':{width}s}  {'value':>8s}  unit", "-" * (width + 20)]
    lines += [f"{name:{width}s}  {value:>8s}  {unit}" for name, value, unit in rows]
    return "\n".join(lines)


def _pick_row(world) -> tuple[str, str, str]:  # type: ignore[no-untyped-def]
    """Wall and sim time of one scripted top-down pick of a 5 cm cube (a fresh cell)."""
    import numpy as np

    from cell.planning.kinematics import Kinematics
    from robots.sim.backend import make_backend
    from robots.sim.objects import find_object, list_objects
    from robots.sim.scripted import top_down_pick, top_down_pose

    cell = make_backend(CellConfig())
    try:
        w = cell.world
        assert w is not None
        cube = w.add_object(find_object(list_objects("primitives"), "cube_50"), (0.5, 0.0, 0.03))
        w.step(120)
        kin = Kinematics(T_world_base=w.T_world_base)
        t0, t = w.time, time.perf_counter()
        top_down_pick(cell, kin, top_down_pose(np.array([0.5, 0.0, 0.035])), object_ids=(cube.body_id,))
        wall = time.perf_counter() - t
        return (f"scripted pick, 5 cm cube ({w.time - t0:.1f} s sim)", f"{1000 * wall:.0f}", "ms")
    finally:
        cell.close()
