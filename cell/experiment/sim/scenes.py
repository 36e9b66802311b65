"""Clutter scenes in the work area: ``pile`` (dropped into a temporary box, settled, box removed),
``packed`` (upright, random yaw, no overlaps) and ``single`` (one object, random orientation).

Every random choice comes from the ``rng`` passed in, and the physics is stepped a fixed number
of times (then on, in fixed chunks, until nothing moves), so one seed in a freshly built world
gives bit-identical object poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as p
import trimesh
from scipy.spatial import ConvexHull, QhullError

from cell.config import CellConfig, SceneConfig
from cell.errors import UserError
from robots.sim.objects import ObjectSpec, find_object, list_objects
from robots.sim.world import SimObject, SimWorld
from robots.types import CameraFrame, FloatArray, pos_quat_from_pose

PILE_CAPACITY = 1.5  # pile: summed lying footprints may cover this multiple of the area (objects stack)
PACKED_GAP = 0.005  # m between the footprint circles of packed objects
PACKED_TRIES = 200  # positions/yaws tried per object within one layout
PACKED_LAYOUTS = 10  # whole layouts restarted before giving up
PACKED_REDRAWS = 20  # random objects swapped for another draw when no layout is found
STABLE_TILT_DEG = 12.0  # a procedural packed object rests on a face it needs this much tilt to tip off
PACKED_DROP = 0.004  # m above the table a packed object starts (PyBullet's collision margin)
PACKED_MAX_COVER = 0.7  # standing footprints above this share of the area cannot be laid out at random
WALL_HEIGHT = 0.25
STAGING = (0.0, 3.0, 2.0)  # where an object is loaded to measure it, far from everything: from the robot's base
STILL_SPEED = 0.005  # m/s: a scene is settled when no object moves faster than this
STILL_SPIN = 0.05  # rad/s, and none turns faster than this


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
    if cfg.named_set and not cfg.object_names:  # draw from the named set only
        from cell.config.object_sets import get_object_set

        specs = [find_object(specs, name) for name in get_object_set(cfg.named_set).names]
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


def _staging(world: SimWorld) -> FloatArray:
    """STAGING beside the cell wherever it stands (a cell built 3 m from the world origin held
    its objects inside the cell's parts)."""
    bx, by, _ = world.config.robot.base_position
    return np.array([bx + STAGING[0], by + STAGING[1], float(world.table_height) + STAGING[2]])


def _load_staged(world: SimWorld, specs: list[ObjectSpec]) -> list[SimObject]:
    objs, at = [], _staging(world)
    for k, s in enumerate(specs):
        objs.append(world.add_object(s, (float(at[0]) + 0.5 * k, float(at[1]), float(at[2]))))
    return objs


def _freeze(world: SimWorld, obj: SimObject, pos: FloatArray, quat: FloatArray) -> None:
    p.resetBasePositionAndOrientation(obj.body_id, pos.tolist(), quat.tolist(), physicsClientId=world.client)
    p.resetBaseVelocity(obj.body_id, [0, 0, 0], [0, 0, 0], physicsClientId=world.client)
    p.changeDynamics(obj.body_id, -1, activationState=p.ACTIVATION_STATE_WAKE_UP, physicsClientId=world.client)


def _park(world: SimWorld, objs: list[SimObject]) -> None:
    """Hold not-yet-placed objects still at the staging area (gravity would drop them)."""
    at = _staging(world)
    for k, o in enumerate(objs):
        _freeze(world, o, at + np.array([0.5 * k, 0.0, 0.0]), np.array([0.0, 0, 0, 1]))


@dataclass(frozen=True)
class WorkArea:
    """The square on the table where a scene's objects go (``[world]`` work_area_*)."""

    center: tuple[float, float]
    size: float

    @classmethod
    def of(cls, world: SimWorld) -> WorkArea:
        w = world.config.world
        return cls(tuple(w.work_area_center), float(w.work_area_size))  # type: ignore[arg-type]


def build_scene(
    world: SimWorld, cfg: SceneConfig, rng: np.random.Generator, area: WorkArea | None = None
) -> list[SimObject]:
    """Add and settle the scene's objects in ``area`` (default: the world's work area); returns them
    (also in ``world.objects``)."""
    area = area or WorkArea.of(world)
    if world.objects:
        raise UserError(f"the world already holds {len(world.objects)} objects; clear_objects() first")
    specs = choose_specs(cfg, rng, n=1) if cfg.protocol == "single" else choose_specs(cfg, rng)
    builder = {"pile": _pile, "packed": _packed, "single": _single}[cfg.protocol]
    objs = _load_staged(world, specs)
    try:
        builder(world, cfg, area, rng, objs)
        settle_until_still(world, float(world.config.sim.settle_max_time))
    except BaseException:
        world.clear_objects()
        raise
    return objs


def _settle(world: SimWorld, seconds: float) -> None:
    world.step(round(seconds / world.time_step))


def settle_until_still(world: SimWorld, max_seconds: float, chunk: float = 0.1) -> float:
    """Step until no object moves faster than ``STILL_SPEED`` / ``STILL_SPIN`` (a sleeping one is
    still), at most ``max_seconds``; returns the time stepped. A fixed settle time left a cup still
    toppling or a plate still sliding when the first frame was taken: the grasp was planned on a
    scene that then moved away from it (4 of 7 ``knocked_before_close`` on the YCB training pile)."""
    steps, done = round(chunk / world.time_step), 0
    while done * world.time_step < max_seconds and _moving(world):
        world.step(steps)
        done += steps
    return done * world.time_step


def _moving(world: SimWorld) -> bool:
    """Whether an object on the table still moves (one fallen to the floor may roll on for ever;
    tidying takes it away)."""
    for o in world.objects:
        if world.aabb(o.body_id)[1][2] < world.table_height:
            continue
        lin, ang = p.getBaseVelocity(o.body_id, physicsClientId=world.client)
        if math.hypot(*lin) > STILL_SPEED or math.hypot(*ang) > STILL_SPIN:
            return True
    return False


def _pile(world: SimWorld, cfg: SceneConfig, area: WorkArea, rng: np.random.Generator, objs: list[SimObject]) -> None:
    size, (cx, cy) = area.size, area.center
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


@dataclass(frozen=True)
class _Stance:
    """How a packed object stands: base orientation before its yaw, and, in the yaw-0 frame, the
    half extents of its footprint rectangle, the rectangle centre's offset from the base origin and
    the lowest point's height below it."""

    quat: FloatArray
    half: FloatArray
    offset: FloatArray
    bottom: float


_STANCE_CACHE: dict[tuple[str, float, str], _Stance] = {}


def _stance(world: SimWorld, obj: SimObject) -> _Stance:
    """Primitives and YCB models keep their URDF orientation (their natural up: a bowl stays a bowl).
    Procedural blobs have none: about 40% lie flat in their URDF frame, and their centre of mass (the
    link origin) is off the mesh centre, so "stand on the longest axis" topples most of them. They
    rest on the face of their convex hull with the smallest footprint among the faces they cannot
    tip off without a tilt of at least STABLE_TILT_DEG.

    Footprints come from the collision vertices, not PyBullet's AABB: that one bounds each convex
    part's rotated local box, and grows by up to ~40% for a turned compound shape.
    """
    key = (str(obj.spec.urdf), float(obj.spec.scale), world.config.sim.object_collision)  # shapes differ by mode
    if key in _STANCE_CACHE:
        return _STANCE_CACHE[key]
    c = world.client
    n, verts = p.getMeshData(obj.body_id, -1, physicsClientId=c)  # all convex parts, link frame, scaled
    if n < 4:  # primitive shapes have no mesh: their AABB as loaded is exact
        base = _staging(world)
        p.resetBasePositionAndOrientation(obj.body_id, base.tolist(), [0, 0, 0, 1], physicsClientId=c)
        lo, hi = world.aabb(obj.body_id)
        stance = _Stance(
            np.array([0.0, 0, 0, 1]), (hi - lo)[:2] / 2, (lo + hi)[:2] / 2 - base[:2], float(lo[2] - base[2])
        )
    else:
        v = np.asarray(verts, dtype=float)
        R = np.eye(3)
        if obj.spec.library == "procedural":
            com = np.array(p.getDynamicsInfo(obj.body_id, -1, physicsClientId=c)[3])  # local inertial position
            R = _resting_rotation(v, com)
        w = v @ R.T
        lo, hi = w.min(axis=0), w.max(axis=0)
        x, y, z, qw = _quat_from_matrix(R)
        stance = _Stance(np.array([x, y, z, qw]), (hi - lo)[:2] / 2, (lo + hi)[:2] / 2, float(lo[2]))
    _STANCE_CACHE[key] = stance
    return stance


def _resting_rotation(verts: FloatArray, com: FloatArray) -> FloatArray:
    """Rotation that sets the hull face chosen by ``_stance`` on the table (its outward normal to -z)."""
    hull = trimesh.Trimesh(verts).convex_hull
    best: tuple[float, FloatArray] | None = None  # (footprint area, rotation)
    steadiest: tuple[float, FloatArray] | None = None  # (tilt margin, rotation) as a fallback
    seen: list[FloatArray] = []
    for normal in hull.face_normals:
        if any(float(normal @ s) > 1 - 1e-6 for s in seen):
            continue  # a coplanar face of a plane already tried
        seen.append(normal)
        depth = hull.vertices @ normal
        top = float(depth.max())
        on_plane = hull.vertices[depth > top - 1e-5]
        R = _rotation_to(normal, np.array([0.0, 0.0, -1.0]))
        flat = on_plane @ R.T
        c2 = (R @ com)[:2]
        height = top - float(normal @ com)  # centre of mass above the face
        margin = _inside_distance(flat[:, :2], c2) if len(on_plane) >= 3 else -1.0
        tilt = math.degrees(math.atan2(margin, max(height, 1e-9)))
        if steadiest is None or tilt > steadiest[0]:
            steadiest = (tilt, R)
        if tilt >= STABLE_TILT_DEG:
            ext = np.ptp(hull.vertices @ R.T, axis=0)
            area = float(ext[0] * ext[1])
            if best is None or area < best[0]:
                best = (area, R)
    assert steadiest is not None
    return (best or steadiest)[1]


def _inside_distance(poly: FloatArray, pt: FloatArray) -> float:
    """Distance from ``pt`` to the boundary of the convex hull of ``poly``; negative outside."""
    try:
        eq = ConvexHull(poly).equations  # unit outward normals: n . x + d <= 0 inside
    except QhullError:  # degenerate (collinear) support
        return -1.0
    return float(-np.max(eq[:, :2] @ pt + eq[:, 2]))


def _rotation_to(a: FloatArray, b: FloatArray) -> FloatArray:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b``."""
    v, cos = np.cross(a, b), float(a @ b)
    if cos < -1 + 1e-9:  # opposite: half a turn about any axis normal to a
        axis = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + cos)


def _quat_from_matrix(R: FloatArray) -> FloatArray:
    """xyzw quaternion of a rotation matrix."""
    w, x, y, z = trimesh.transformations.quaternion_from_matrix(np.pad(R, ((0, 1), (0, 1))) + np.diag([0, 0, 0, 1.0]))
    return np.array([x, y, z, w])


def _quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.array(p.multiplyTransforms([0, 0, 0], a.tolist(), [0, 0, 0], b.tolist())[1])


def _rot2(yaw: float) -> FloatArray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _separated(
    c: FloatArray, axes: FloatArray, half: FloatArray, placed: list[tuple[FloatArray, FloatArray, FloatArray]]
) -> bool:
    """Separating-axis test of one oriented rectangle against every placed one, with PACKED_GAP."""
    for c2, axes2, half2 in placed:
        d = c2 - c
        for a in (*axes.T, *axes2.T):  # the rectangles' edge normals
            ra = np.abs(axes.T @ a) @ half
            rb = np.abs(axes2.T @ a) @ half2
            if abs(float(d @ a)) >= ra + rb + PACKED_GAP:
                break
        else:
            return False
    return True


def _packed_layout(
    halves: list[FloatArray], size: float, center: FloatArray, rng: np.random.Generator
) -> tuple[list[tuple[FloatArray, float]], int]:
    """Place yawed rectangles in the square without overlap: each one, in turn, takes the free
    candidate (of PACKED_TRIES random positions and yaws) nearest to a corner drawn for the layout.
    Pure first-fit random placement jams near half coverage, and five procedural blobs (about
    92 x 122 mm lying) cover 45-60% of a 30 cm square; packing toward a corner leaves room for the
    later ones. Restarted PACKED_LAYOUTS times. Returns (centre, yaw) per rectangle and, when not
    all fit, how many the best attempt placed."""
    best = 0
    for _ in range(PACKED_LAYOUTS):
        corner = center + (size / 2) * rng.choice([-1.0, 1.0], size=2)
        placed: list[tuple[FloatArray, FloatArray, FloatArray]] = []
        out: list[tuple[FloatArray, float]] = []
        for half in halves:
            pick: tuple[float, FloatArray, FloatArray, float] | None = None
            for _ in range(PACKED_TRIES):
                yaw = float(rng.uniform(-np.pi, np.pi))
                axes = _rot2(yaw)
                reach = np.abs(axes) @ half  # half extents of the turned rectangle's box
                m = size / 2 - reach
                if np.any(m < 0):
                    continue
                c = center + rng.uniform(-m, m)
                score = float(np.abs(c - corner).sum())
                if (pick is None or score < pick[0]) and _separated(c, axes, half, placed):
                    pick = (score, c, axes, yaw)
            if pick is None:
                break
            placed.append((pick[1], pick[2], half))
            out.append((pick[1], pick[3]))
        if len(out) == len(halves):
            return out, len(out)
        best = max(best, len(out))
    return [], best


def _packed(world: SimWorld, cfg: SceneConfig, area: WorkArea, rng: np.random.Generator, objs: list[SimObject]) -> None:
    size, center = area.size, np.array(area.center, dtype=float)
    stances = [_stance(world, o) for o in objs]
    _park(world, objs)
    for _ in range(PACKED_REDRAWS + 1):
        order = sorted(range(len(objs)), key=lambda i: -float(stances[i].half[0] * stances[i].half[1]))
        area = sum(4 * float(s.half[0] * s.half[1]) for s in stances)
        wide = [objs[i].name for i in order if 2 * float(np.max(stances[i].half)) > size]
        placed: list[tuple[FloatArray, float]] = []
        n = 0
        if not wide and area <= PACKED_MAX_COVER * size * size:  # else no random layout can succeed
            placed, n = _packed_layout([stances[i].half for i in order], size, center, rng)  # largest first
        if placed or cfg.object_names or (n and n < len(objs) - 2):  # one swap cannot rescue a far miss
            break
        # Randomly drawn objects: swap the largest for another draw rather than fail the scene
        # (VGN's packed scenes instead keep fewer objects). Deterministic: the same rng.
        big = order[0]
        world.remove_object(objs[big].body_id)
        objs[big] = world.add_object(choose_specs(cfg, rng, n=1)[0], tuple(_staging(world).tolist()))
        stances[big] = _stance(world, objs[big])
        _park(world, objs)
    if not placed:
        why = (
            f"objects {wide} are wider than the work area"
            if wide
            else f"their standing footprints cover {area:.3f} m^2 (at most {PACKED_MAX_COVER:.0%} can be laid out)"
            if area > PACKED_MAX_COVER * size * size
            else f"no layout without overlap found ({PACKED_LAYOUTS} tried)"
        )
        raise SceneCapacityError(
            f"packed: placed at most {n} of {len(objs)} objects in the {size:.2f} x {size:.2f} m work area: "
            f"{why}; use fewer or smaller objects"
        )
    for i, (c, yaw) in zip(order, placed, strict=True):
        s = stances[i]
        xy = c - _rot2(yaw) @ s.offset  # base origin from the footprint centre
        z = world.table_height - s.bottom + PACKED_DROP
        _freeze(world, objs[i], np.array([xy[0], xy[1], z]), _quat_mul(_yaw_quat(yaw), s.quat))
    _settle(world, cfg_settle(world))


def _single(world: SimWorld, cfg: SceneConfig, area: WorkArea, rng: np.random.Generator, objs: list[SimObject]) -> None:
    (cx, cy) = area.center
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
    area = WorkArea.of(world)
    return {
        "table_height": world.table_height,
        "work_area": {"center": list(area.center), "size": area.size},
        "bin_pose": world.bin_pose.tolist(),
        "objects": out,
    }


def capture_scene(config: CellConfig) -> tuple[CameraFrame, float]:
    """Build the configured scene (seeded by ``config.scene.seed``) in a fresh simulated cell,
    capture one frame from the main camera and close the cell: (frame, table height)."""
    from robots.sim.backend import make_backend

    cell = make_backend(config)
    try:
        build_scene(cell.world, config.scene, scene_rng(config.scene.seed))
        return cell.camera.capture(), cell.world.table_height
    finally:
        cell.close()
