"""Clutter scenes in the work area: ``pile`` (dropped into a temporary box, settled, box removed),
``packed`` (upright, random yaw, no overlaps) and ``single`` (one object, random orientation).

Every random choice comes from the ``rng`` passed in, and the physics is stepped a fixed number
of times, so one seed in a freshly built world gives bit-identical object poses.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from cell.cli.errors import UserError
from cell.config import SceneConfig
from cell.types import FloatArray, pos_quat_from_pose
from robots.sim.objects import ObjectSpec, find_object, list_objects
from robots.sim.world import SimObject, SimWorld

PILE_CAPACITY = 1.5  # pile: summed lying footprints may cover this multiple of the area (objects stack)
PACKED_GAP = 0.005  # m between the footprint circles of packed objects
PACKED_TRIES = 200
WALL_HEIGHT = 0.25
STAGING = (0.0, 3.0, 2.0)  # where an object is loaded to measure it, far from everything


class SceneCapacityError(UserError):
    """More (or larger) objects than the work area can hold for this protocol."""


def scene_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def _random_quat(rng: np.random.Generator) -> FloatArray:
    q = rng.standard_normal(4)
    return q / np.linalg.norm(q)


def _yaw_quat(yaw: float) -> FloatArray:
    return np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])


def choose_specs(cfg: SceneConfig, rng: np.random.Generator, n: int | None = None) -> list[ObjectSpec]:
    specs = list_objects(
        cfg.object_set, cfg.objects_dir, scale=cfg.object_scale, mass=cfg.object_mass, friction=cfg.object_friction
    )
    n = cfg.objects if n is None else n
    if cfg.object_names:
        chosen = [find_object(specs, name) for name in cfg.object_names]
        if len(chosen) < n:  # cycle through the named objects
            chosen = [chosen[i % len(chosen)] for i in range(n)]
        return chosen[:n]
    idx = rng.choice(len(specs), size=n, replace=n > len(specs))
    return [specs[int(i)] for i in idx]


def _extents(world: SimWorld, obj: SimObject) -> FloatArray:
    lo, hi = world.aabb(obj.body_id)
    return hi - lo


def _walls(world: SimWorld, center: tuple[float, float], size: float) -> list[int]:
    cx, cy = center
    t, h = 0.01, WALL_HEIGHT
    z = world.table_height + h / 2
    rgba = (0.8, 0.8, 0.8, 0.3)
    return [world._box((size / 2 + t, t / 2, h / 2), (cx, cy + s * (size / 2 + t / 2), z), rgba) for s in (-1, 1)] + [
        world._box((t / 2, size / 2 + t, h / 2), (cx + s * (size / 2 + t / 2), cy, z), rgba) for s in (-1, 1)
    ]


def _load_staged(world: SimWorld, specs: list[ObjectSpec]) -> list[SimObject]:
    objs = []
    for k, s in enumerate(specs):
        objs.append(world.add_object(s, (STAGING[0] + 0.5 * k, STAGING[1], STAGING[2])))
    return objs


def _freeze(world: SimWorld, obj: SimObject, pos: FloatArray, quat: FloatArray) -> None:
    p.resetBasePositionAndOrientation(obj.body_id, pos.tolist(), quat.tolist(), physicsClientId=world.client)
    p.resetBaseVelocity(obj.body_id, [0, 0, 0], [0, 0, 0], physicsClientId=world.client)
    p.changeDynamics(obj.body_id, -1, activationState=p.ACTIVATION_STATE_WAKE_UP, physicsClientId=world.client)


def _park(world: SimWorld, objs: list[SimObject]) -> None:
    """Hold not-yet-placed objects still at the staging area (gravity would drop them)."""
    for k, o in enumerate(objs):
        _freeze(world, o, np.array([STAGING[0] + 0.5 * k, STAGING[1], STAGING[2]]), np.array([0.0, 0, 0, 1]))


def build_scene(world: SimWorld, cfg: SceneConfig, rng: np.random.Generator) -> list[SimObject]:
    """Add and settle the scene's objects; returns them (also in ``world.objects``)."""
    if world.objects:
        raise UserError(f"the world already holds {len(world.objects)} objects; clear_objects() first")
    specs = choose_specs(cfg, rng, n=1) if cfg.protocol == "single" else choose_specs(cfg, rng)
    builder = {"pile": _pile, "packed": _packed, "single": _single}[cfg.protocol]
    objs = _load_staged(world, specs)
    try:
        builder(world, cfg, rng, objs)
    except BaseException:
        world.clear_objects()
        raise
    return objs


def _settle(world: SimWorld, seconds: float) -> None:
    world.step(round(seconds / world.time_step))


def _pile(world: SimWorld, cfg: SceneConfig, rng: np.random.Generator, objs: list[SimObject]) -> None:
    size, (cx, cy) = cfg.work_area_size, cfg.work_area_center
    ext = [np.sort(_extents(world, o)) for o in objs]
    footprint = sum(float(e[1] * e[2]) for e in ext)
    if footprint > PILE_CAPACITY * size * size:
        raise SceneCapacityError(
            f"pile of {len(objs)} objects: their lying footprints ({footprint:.3f} m^2) exceed "
            f"{PILE_CAPACITY} x the {size:.2f} x {size:.2f} m work area; use fewer or smaller objects"
        )
    too_big = [o.name for o, e in zip(objs, ext, strict=True) if e[1] > size]
    if too_big:
        raise SceneCapacityError(f"objects {too_big} are wider than the {size:.2f} m work area")
    walls = _walls(world, (cx, cy), size)
    top = world.table_height
    for k, (o, e) in enumerate(zip(objs, ext, strict=True)):
        r = float(np.linalg.norm(e)) / 2
        m = max(0.0, size / 2 - r)
        xy = np.array([cx, cy]) + rng.uniform(-m, m, 2)
        z = max(top, world.table_height) + r + 0.02
        _freeze(world, o, np.array([xy[0], xy[1], z]), _random_quat(rng))
        _park(world, objs[k + 1 :])
        _settle(world, 0.3)
        _park(world, objs[k + 1 :])
        top = max(float(world.aabb(q.body_id)[1][2]) for q in objs[: k + 1])
    _settle(world, cfg_settle(world))
    for w in walls:
        p.removeBody(w, physicsClientId=world.client)
    _settle(world, 0.5)


def cfg_settle(world: SimWorld) -> float:
    return float(world.config.sim.settle_time)


def _packed(world: SimWorld, cfg: SceneConfig, rng: np.random.Generator, objs: list[SimObject]) -> None:
    size, (cx, cy) = cfg.work_area_size, cfg.work_area_center
    placed: list[tuple[FloatArray, float]] = []
    for k, o in enumerate(objs):
        lo, hi = world.aabb(o.body_id)  # upright, as loaded (URDF orientation)
        r = float(np.linalg.norm((hi - lo)[:2])) / 2
        m = size / 2 - r
        if m < 0:
            raise SceneCapacityError(
                f"object {o.name!r} ({2 * r:.3f} m across) does not fit the {size:.2f} m work area"
            )
        for _ in range(PACKED_TRIES):
            xy = np.array([cx, cy]) + rng.uniform(-m, m, 2)
            if all(np.linalg.norm(xy - c) >= r + rc + PACKED_GAP for c, rc in placed):
                break
        else:
            raise SceneCapacityError(
                f"packed: placed {k} of {len(objs)} objects in the {size:.2f} x {size:.2f} m work area "
                f"without overlap; {o.name!r} does not fit: use fewer or smaller objects"
            )
        placed.append((xy, r))
        yaw = float(rng.uniform(-np.pi, np.pi))
        q = _yaw_quat(yaw)
        _freeze(world, o, np.array([xy[0], xy[1], 1.0]), q)
        lo, _ = world.aabb(o.body_id)
        _freeze(world, o, np.array([xy[0], xy[1], 1.0 - (lo[2] - world.table_height) + 0.002]), q)
    _settle(world, cfg_settle(world))


def _single(world: SimWorld, cfg: SceneConfig, rng: np.random.Generator, objs: list[SimObject]) -> None:
    (cx, cy) = cfg.work_area_center
    o = objs[0]
    r = float(np.linalg.norm(_extents(world, o))) / 2
    xy = np.array([cx, cy]) + rng.uniform(-0.03, 0.03, 2)
    _freeze(world, o, np.array([xy[0], xy[1], world.table_height + r + 0.01]), _random_quat(rng))
    _settle(world, cfg_settle(world))


def describe_scene(world: SimWorld) -> dict[str, object]:
    """JSON-ready description: each object's name, model, pose and world AABB."""
    out = []
    for o in world.objects:
        pos, quat = pos_quat_from_pose(world.object_pose(o.body_id))
        lo, hi = world.aabb(o.body_id)
        out.append(
            {
                "name": o.name,
                "model": o.spec.name,
                "library": o.spec.library,
                "urdf": str(o.spec.urdf),
                "body_id": o.body_id,
                "pose": world.object_pose(o.body_id).tolist(),
                "position": pos.tolist(),
                "quaternion_xyzw": quat.tolist(),
                "aabb_min": lo.tolist(),
                "aabb_max": hi.tolist(),
            }
        )
    cfg = world.config.scene
    return {
        "table_height": world.table_height,
        "work_area": {"center": list(cfg.work_area_center), "size": cfg.work_area_size},
        "bin_pose": world.bin_pose.tolist(),
        "objects": out,
    }
