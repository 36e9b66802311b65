"""Planning scene (python-fcl): the robot's collision meshes, table, bin and the observed scene.

The robot is the composed URDF's collision geometry (BVH meshes, pad boxes) posed by pinocchio
with the gripper locked open (the widest shape). The world is what the robot knows: the table
and bin from config and the perceived cloud as an octree (never the simulator's ground truth).

Three explicit, named modes change what counts as a collision:
- ``allow_finger_contact(region)``: during the last centimetres of the approach the gripper may
  touch observed voxels inside ``region`` (the object being grasped); nothing else.
- ``attach_object(...)``: after closing, the object moves with the TCP. Its observed points are
  removed from the octree and its box is checked against the world and the arm.
- ``detach_object()``: after the drop.

Speed: each check first compares world AABBs (numpy, all pairs at once) and calls fcl only for
overlapping pairs; most states need a handful of fcl calls.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass, field

import fcl
import numpy as np
import pinocchio as pin

from cell.planning.broadphase import boxes_and_pairs
from cell.planning.components import point_components
from cell.planning.kinematics import Kinematics
from cell.types import PointCloud
from robots.types import FloatArray

ARM_LINKS = (
    "base_link",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)
# chain index used for adjacency: everything rigid on wrist 3 (ee_link, the whole gripper) is 7
_CHAIN = {name: i for i, name in enumerate(ARM_LINKS)}
GRIPPER_CHAIN_INDEX = 7


@dataclass(frozen=True)
class Box:
    """An oriented box: pose of its centre and full edge lengths."""

    T_world: FloatArray
    size: tuple[float, float, float]

    def contains(self, points: FloatArray, margin: float = 0.0) -> np.ndarray:
        local = (points - self.T_world[:3, 3]) @ self.T_world[:3, :3]
        half = np.asarray(self.size) / 2.0 + margin
        return np.all(np.abs(local) <= half, axis=1)

    def corners(self) -> FloatArray:
        h = np.asarray(self.size) / 2.0
        s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        return (s * h) @ self.T_world[:3, :3].T + self.T_world[:3, 3]


def box_from_points(points: FloatArray, T_world_frame: FloatArray, margin: float = 0.0) -> Box:
    """Smallest box aligned with ``T_world_frame`` around ``points`` (world), grown by ``margin``."""
    local = (points - T_world_frame[:3, 3]) @ T_world_frame[:3, :3]
    lo, hi = local.min(axis=0) - margin, local.max(axis=0) + margin
    T = T_world_frame.copy()
    T[:3, 3] = T_world_frame[:3, :3] @ ((lo + hi) / 2.0) + T_world_frame[:3, 3]
    size = tuple(float(v) for v in np.maximum(hi - lo, 1e-4))
    return Box(T, size)  # type: ignore[arg-type]


def _box_corners(half: FloatArray) -> FloatArray:
    return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float) * half


def _tf(T: FloatArray) -> fcl.Transform:
    return fcl.Transform(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def octree_from_points(points: FloatArray, resolution: float) -> fcl.OcTree | None:
    """An fcl octree of occupied voxels at ``points`` (octomap binary data, as fcl wants it)."""
    import octomap

    if len(points) == 0:
        return None
    tree = octomap.OcTree(resolution)
    tree.updateNodes(np.ascontiguousarray(points, dtype=float), True)
    tree.updateInnerOccupancy()
    buf = tree.writeBinary()
    # fcl parses only the tree data that follows the text header of octomap's .bt format
    i = buf.find(b"data\n")
    if i < 0:
        raise RuntimeError("octomap binary data has no 'data' header line")
    return fcl.OcTree(resolution, np.frombuffer(buf[i + 5 :], np.int8).tolist())


@dataclass
class _Geom:
    name: str
    chain: int  # index along the arm (adjacency), 7 = gripper
    finger: bool  # a finger part (may touch the target during the approach)
    joint: int  # parent joint in the reduced model
    placement: FloatArray  # 4x4, geometry in its parent joint frame
    obj: fcl.CollisionObject
    corners: FloatArray  # 8 x 3 local AABB corners


@dataclass
class _EnvObject:
    name: str
    obj: fcl.CollisionObject
    lo: FloatArray
    hi: FloatArray
    kind: str  # "static" | "observed" | "observed_outside_region"


@dataclass
class _Attached:
    box: Box  # in the TCP frame (T_world is T_tcp_box here)
    obj: fcl.CollisionObject
    corners: FloatArray = field(default_factory=lambda: np.zeros((8, 3)))
    may_touch: frozenset[str] = frozenset()  # world objects it may touch now (its support, lifting off)


_GEOM_CACHE: dict[tuple[str, tuple[int, ...]], list[_Geom]] = {}
_PAIR_CACHE: dict[tuple[str, tuple[int, ...]], tuple] = {}


def _robot_geoms(kin: Kinematics) -> list[_Geom]:
    """The robot's collision geometry as fcl objects (loaded once per URDF and process: the
    objects are shared between scenes, every check sets their transforms first)."""
    import trimesh

    key = (str(kin.urdf), tuple(kin.locked_joint_ids))
    if key in _GEOM_CACHE:
        return _GEOM_CACHE[key]
    full = kin.full_model
    gfull = pin.buildGeomFromUrdf(full, str(kin.urdf), pin.GeometryType.COLLISION, package_dirs=kin.package_dirs)
    if kin.locked_joint_ids:
        _, gmodel = pin.buildReducedModel(full, gfull, kin.locked_joint_ids, pin.neutral(full))
    else:
        gmodel = gfull
    geoms: list[_Geom] = []
    for go in gmodel.geometryObjects:
        frame = kin.model.frames[go.parentFrame].name if go.parentFrame < len(kin.model.frames) else ""
        link = go.name.rsplit("_", 1)[0]
        chain = _CHAIN.get(link, _CHAIN.get(frame, GRIPPER_CHAIN_INDEX))
        if link == "ee_link":
            chain = _CHAIN["wrist_3_link"]
        geom = go.geometry
        if type(geom).__name__ == "Box":
            half = np.asarray(geom.halfSide, float)
            fgeom = fcl.Box(*(2 * half))
            corners = _box_corners(half)
        elif type(geom).__name__ == "Cylinder":  # along its z (the UR5e's longer segments)
            r, hl = float(geom.radius), float(geom.halfLength)
            fgeom = fcl.Cylinder(r, 2 * hl)
            corners = _box_corners(np.array([r, r, hl]))
        else:
            mesh = trimesh.load(go.meshPath, force="mesh")
            verts = np.asarray(mesh.vertices, float) * np.asarray(go.meshScale, float)
            fgeom = fcl.BVHModel()
            fgeom.beginModel(len(verts), len(mesh.faces))
            fgeom.addSubModel(verts, np.asarray(mesh.faces, np.int64))
            fgeom.endModel()
            lo, hi = verts.min(axis=0), verts.max(axis=0)
            corners = _box_corners((hi - lo) / 2.0) + (hi + lo) / 2.0
        finger = any(k in link for k in ("finger", "knuckle", "pad"))
        geoms.append(
            _Geom(link, chain, finger, go.parentJoint, go.placement.homogeneous, fcl.CollisionObject(fgeom), corners)
        )
    _GEOM_CACHE[key] = geoms
    return geoms


class PlanningScene:
    """Collision checking of robot configurations against itself and the known world."""

    def __init__(self, kin: Kinematics, *, octree_resolution: float = 0.01) -> None:
        self.kin = kin
        self.resolution = octree_resolution
        self.geoms = _robot_geoms(kin)
        # the base cannot move: it is never checked against the world
        self._moving = np.array([g.chain > 0 for g in self.geoms])
        self._is_gripper = np.array([g.chain == GRIPPER_CHAIN_INDEX for g in self.geoms])
        self._is_finger = np.array([g.finger for g in self.geoms])
        self._joint_idx = np.array([g.joint for g in self.geoms])
        self._placements = np.stack([g.placement for g in self.geoms])
        self._corners = np.stack([g.corners for g in self.geoms])  # G x 8 x 3
        self.static: list[_EnvObject] = []
        self._env_cache: tuple | None = None
        self._env_key: tuple | None = None
        self.observed_points = np.zeros((0, 3))
        self._observed: _EnvObject | None = None
        self._observed_outside: _EnvObject | None = None
        self.contact_region: Box | None = None
        self.attached: _Attached | None = None
        key = (str(kin.urdf), tuple(kin.locked_joint_ids))
        if key not in _PAIR_CACHE:
            pairs = self._choose_self_pairs()
            _PAIR_CACHE[key] = (pairs, self.touching_pairs, self.never_colliding)
        self._self_pairs, self.touching_pairs, self.never_colliding = _PAIR_CACHE[key]
        self._pair_i = np.array([i for i, _ in self._self_pairs], dtype=int)
        self._pair_j = np.array([j for _, j in self._self_pairs], dtype=int)
        self.n_checks = 0
        self._components: tuple[FloatArray, float, np.ndarray] | None = None

    # ------------------------------------------------------------------ world
    def add_box(self, name: str, size: tuple[float, float, float], T_world: FloatArray) -> None:
        box = Box(np.asarray(T_world, float), size)
        obj = fcl.CollisionObject(fcl.Box(*size), _tf(box.T_world))
        c = box.corners()
        self.static.append(_EnvObject(name, obj, c.min(axis=0), c.max(axis=0), "static"))
        self._env_cache = None

    def remove(self, name: str) -> None:
        self.static = [o for o in self.static if o.name != name]
        self._env_cache = None

    def set_observed_cloud(self, cloud: PointCloud | FloatArray, *, min_z: float | None = None) -> None:
        """Replace the observed scene by the voxels of ``cloud`` (world frame). Points below
        ``min_z`` (the table surface, which the table box already covers) are dropped."""
        pts = cloud.points if isinstance(cloud, PointCloud) else np.asarray(cloud, float).reshape(-1, 3)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if min_z is not None:
            pts = pts[pts[:, 2] >= min_z]
        self.observed_points = pts
        self._rebuild_observed()

    def observed_components(self, radius: float) -> np.ndarray:
        """``point_components`` (labels) of the observed points, kept while they are the same array (every
        candidate of a decision plans from the scene as perceived)."""
        c = self._components
        if c is None or c[0] is not self.observed_points or c[1] != radius:
            c = self._components = (self.observed_points, radius, point_components(self.observed_points, radius))
        return c[2]

    def _make_observed(self, pts: FloatArray, kind: str) -> _EnvObject | None:
        tree = octree_from_points(pts, self.resolution)
        if tree is None:
            return None
        h = self.resolution
        return _EnvObject("observed", fcl.CollisionObject(tree, fcl.Transform()), pts.min(0) - h, pts.max(0) + h, kind)

    def _rebuild_observed(self) -> None:
        self._observed = self._make_observed(self.observed_points, "observed")
        self._rebuild_outside()

    def _rebuild_outside(self) -> None:
        self._observed_outside = None
        if self.contact_region is not None:
            keep = ~self.contact_region.contains(self.observed_points, margin=self.resolution)
            self._observed_outside = self._make_observed(self.observed_points[keep], "observed_outside_region")

    # ------------------------------------------------------------------ named modes
    def allow_finger_contact(self, region: Box) -> None:
        """Let the gripper touch observed voxels inside ``region`` (the target) until cleared."""
        self.contact_region = region
        self._rebuild_outside()  # the observed points are unchanged: only the octree without the region is new

    def clear_finger_contact(self) -> None:
        self.contact_region = None
        self._observed_outside = None

    def attach_object(
        self,
        T_world_tcp: FloatArray,
        *,
        points: FloatArray | None = None,
        box: Box | None = None,
        margin: float = 0.005,
    ) -> Box:
        """Attach the grasped object to the TCP: from its observed points (boxed in the TCP frame)
        or a given world box. Its points leave the observed scene. Returns the world box."""
        if box is None:
            if points is None or len(points) == 0:
                raise ValueError("attach_object needs points or a box")
            box = box_from_points(np.asarray(points, float), np.asarray(T_world_tcp, float), margin)
        T_tcp_box = np.linalg.inv(T_world_tcp) @ box.T_world
        self.attached = _Attached(
            Box(T_tcp_box, box.size), fcl.CollisionObject(fcl.Box(*box.size)), _box_corners(np.asarray(box.size) / 2)
        )
        inside = box.contains(self.observed_points, margin=self.resolution)
        if inside.any():
            self.observed_points = self.observed_points[~inside]
            self._rebuild_observed()
        return box

    def detach_object(self) -> None:
        self.attached = None

    @contextlib.contextmanager
    def without_observed(self, mask: np.ndarray) -> Iterator[None]:
        """While inside: the observed points under ``mask`` are not obstacles (the rest of a
        lifted object, which moves with the part held)."""
        state = self.snapshot()
        if np.any(mask):
            self.observed_points = self.observed_points[~np.asarray(mask, bool)]
            self._rebuild_observed()
        try:
            yield
        finally:
            self.restore(state)

    @contextlib.contextmanager
    def attached_may_touch(self, *names: str) -> Iterator[None]:
        """While inside: the attached object may touch these world objects (the support it is
        lifted off: an object resting on the table touches it until it has risen)."""
        att = self.attached
        if att is None:
            yield
            return
        self.attached = dataclasses.replace(att, may_touch=att.may_touch | frozenset(names))
        try:
            yield
        finally:
            if self.attached is not None:
                self.attached = dataclasses.replace(self.attached, may_touch=att.may_touch)

    def snapshot(self) -> tuple:
        """The mutable state (observed scene, contact region, attached object) for ``restore``."""
        return (self.observed_points, self._observed, self._observed_outside, self.contact_region, self.attached)

    def restore(self, state: tuple) -> None:
        (self.observed_points, self._observed, self._observed_outside, self.contact_region, self.attached) = state

    # ------------------------------------------------------------------ checking
    def _choose_self_pairs(self) -> list[tuple[int, int]]:
        """Non-adjacent link pairs, minus pairs that touch by construction (at zero and home) and
        pairs that never collide anywhere in the joint space (``never_colliding_pairs``, sampled
        once per URDF and cached, as MoveIt's setup assistant does)."""
        pairs = []
        for i, gi in enumerate(self.geoms):
            for j in range(i + 1, len(self.geoms)):
                if abs(gi.chain - self.geoms[j].chain) >= 2:
                    pairs.append((i, j))
        touching = set()
        for q in (np.zeros(6), np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0])):
            T = self._geom_poses(q)
            for i, j in pairs:
                if self._collide_pair(self.geoms[i].obj, T[i], self.geoms[j].obj, T[j]):
                    touching.add((i, j))
        self.touching_pairs = sorted(touching)
        pairs = [p for p in pairs if p not in touching]
        never = never_colliding_pairs(self, pairs)
        self.never_colliding = [(self.geoms[i].name, self.geoms[j].name) for i, j in pairs if (i, j) in never]
        return [p for p in pairs if p not in never]

    def _self_hits(self, q: FloatArray, pairs: list[tuple[int, int]]) -> set[tuple[int, int]]:
        T = self._geom_poses(q)
        cw = self._corners @ T[:, :3, :3].transpose(0, 2, 1) + T[:, None, :3, 3]  # matmul: 4x einsum here
        lo, hi = cw.min(axis=1), cw.max(axis=1)
        out = set()
        for i, j in pairs:
            overlap = np.all(lo[i] <= hi[j]) and np.all(hi[i] >= lo[j])
            if overlap and self._collide_pair(self.geoms[i].obj, T[i], self.geoms[j].obj, T[j]):
                out.add((i, j))
        return out

    def _geom_poses(self, q: FloatArray) -> FloatArray:
        """World poses of all robot geometries, G x 4 x 4."""
        pin.forwardKinematics(self.kin.model, self.kin.data, np.asarray(q, float))
        oMi = np.stack([m.homogeneous for m in self.kin.data.oMi])
        return self.kin.T_world_base @ (oMi[self._joint_idx] @ self._placements)

    @staticmethod
    def _collide_pair(a: fcl.CollisionObject, Ta: FloatArray, b: fcl.CollisionObject, Tb: FloatArray | None) -> bool:
        a.setTransform(_tf(Ta))
        if Tb is not None:
            b.setTransform(_tf(Tb))
        return fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()) > 0

    def collisions(self, q: FloatArray, *, first_only: bool = False) -> list[tuple[str, str]]:
        """Colliding (robot part, other) pairs at ``q``; empty when the state is free."""
        self.n_checks += 1
        q = np.asarray(q, float)
        if not np.all(np.isfinite(q)):  # no pose to check: a non-finite state is never free
            return [("robot", "non-finite joint values")]
        T = self._geom_poses(q)
        cw = self._corners @ T[:, :3, :3].transpose(0, 2, 1) + T[:, None, :3, 3]  # matmul: 4x einsum here
        hits: list[tuple[str, str]] = []

        def done() -> bool:
            return first_only and bool(hits)

        # the boxes' overlaps: robot vs static world and the observed octree, then the
        # non-adjacent link pairs (cell.planning.broadphase), each pair then fcl's exact test
        envs, elo, ehi, emask = self._env_table()
        I, J = self._pair_i, self._pair_j
        lo, hi, env_e, env_g, self_k = boxes_and_pairs(cw, elo, ehi, emask, I, J)
        for e, g in zip(env_e.tolist(), env_g.tolist(), strict=True):
            if self._collide_pair(self.geoms[g].obj, T[g], envs[e].obj, None):
                hits.append((self.geoms[g].name, envs[e].name))
                if done():
                    return hits
        for i, j in zip(I[self_k].tolist(), J[self_k].tolist(), strict=True):
            if self._collide_pair(self.geoms[i].obj, T[i], self.geoms[j].obj, T[j]):
                hits.append((self.geoms[i].name, self.geoms[j].name))
                if done():
                    return hits
        # the attached object vs the world and the arm (not the gripper holding it)
        if self.attached is not None:
            T_obj = self.kin.fk(q) @ self.attached.box.T_world
            oc = self.attached.corners @ T_obj[:3, :3].T + T_obj[:3, 3]
            olo, ohi = oc.min(axis=0), oc.max(axis=0)
            others = [o for o in self.static]
            if self._observed is not None:
                others.append(self._observed)
            for env in others:
                if env.name in self.attached.may_touch:
                    continue
                if (
                    np.all(olo <= env.hi)
                    and np.all(ohi >= env.lo)
                    and self._collide_pair(self.attached.obj, T_obj, env.obj, None)
                ):
                    hits.append(("attached_object", env.name))
                    if done():
                        return hits
            overlap = self._moving & ~self._is_gripper & ((olo <= hi) & (ohi >= lo)).all(axis=1)
            for g in np.flatnonzero(overlap):
                if self._collide_pair(self.attached.obj, T_obj, self.geoms[g].obj, T[g]):
                    hits.append(("attached_object", self.geoms[g].name))
                    if done():
                        return hits
        return hits

    def _env_table(self) -> tuple[list[_EnvObject], FloatArray, FloatArray, np.ndarray]:
        """World objects with their AABBs and which robot parts each is checked against
        (cached until the world or a mode changes)."""
        key = (len(self.static), id(self._observed), id(self._observed_outside), id(self.contact_region))
        if self._env_key == key and self._env_cache is not None:
            return self._env_cache
        envs: list[_EnvObject] = list(self.static)
        masks = [self._moving] * len(envs)
        if self._observed is not None:
            if self.contact_region is not None:
                # the gripper sees the octree without the target region; the arm sees all of it
                envs.append(self._observed)
                masks.append(self._moving & ~self._is_gripper)
                if self._observed_outside is not None:
                    envs.append(self._observed_outside)
                    masks.append(self._moving & self._is_gripper)
            else:
                envs.append(self._observed)
                masks.append(self._moving)
        if envs:
            elo = np.stack([e.lo for e in envs])
            ehi = np.stack([e.hi for e in envs])
            emask = np.stack(masks)
        else:
            elo = ehi = np.zeros((0, 3))
            emask = np.zeros((0, len(self.geoms)), dtype=bool)
        self._env_cache = (envs, elo, ehi, emask)
        self._env_key = key
        return self._env_cache

    def in_collision(self, q: FloatArray) -> bool:
        return bool(self.collisions(q, first_only=True))

    def is_valid(self, q: FloatArray) -> bool:
        q = np.asarray(q, float)
        return self.kin.within_limits(q) and not self.in_collision(q)


NEVER_COLLIDING_SAMPLES = 3000


def never_colliding_pairs(scene: PlanningScene, pairs: list[tuple[int, int]]) -> set[tuple[int, int]]:
    """Pairs that collide in none of ``NEVER_COLLIDING_SAMPLES`` seeded uniform configurations,
    cached in ``~/.cache/cell/planning`` by the URDF's content (a few seconds the first time)."""
    import hashlib
    import json
    from pathlib import Path

    names = [(scene.geoms[i].name, scene.geoms[j].name) for i, j in pairs]
    h = hashlib.sha256(Path(scene.kin.urdf).read_bytes())
    h.update(json.dumps([names, NEVER_COLLIDING_SAMPLES, scene.kin.lower.tolist(), scene.kin.upper.tolist()]).encode())
    cache = Path.home() / ".cache" / "cell" / "planning" / f"never-colliding-{h.hexdigest()[:16]}.json"
    if cache.is_file():
        try:
            saved = {tuple(p) for p in json.loads(cache.read_text())}
            return {p for p, n in zip(pairs, names, strict=True) if n in saved}
        except (ValueError, TypeError):
            pass  # a damaged cache is recomputed
    rng = np.random.default_rng(0)
    lo, hi = np.maximum(scene.kin.lower, -2 * np.pi), np.minimum(scene.kin.upper, 2 * np.pi)
    remaining = set(pairs)
    for _ in range(NEVER_COLLIDING_SAMPLES):
        remaining -= scene._self_hits(rng.uniform(lo, hi), sorted(remaining))
    import contextlib

    from robots.fileio import write_text_atomic

    with contextlib.suppress(OSError):  # a read-only home: recompute next time
        write_text_atomic(cache, json.dumps(sorted(n for p, n in zip(pairs, names, strict=True) if p in remaining)))
    return remaining


def scene_from_config(kin: Kinematics, cfg: object, cloud: PointCloud | FloatArray | None = None) -> PlanningScene:
    """Table and bin from ``cfg.world`` (what the sim builds); the observed cloud (table points
    dropped) when given."""
    p, w = cfg.planning, cfg.world  # type: ignore[attr-defined]
    scene = PlanningScene(kin, octree_resolution=p.octree_resolution)
    add_table_and_bin(scene, w, padding=p.bin_padding)
    if cloud is not None:
        scene.set_observed_cloud(cloud, min_z=w.table_top_z + p.table_clearance)
    return scene


def add_table_and_bin(scene: PlanningScene, p: object, padding: float = 0.0) -> None:
    """The table, the floor, the pedestal and the bin of ``p`` (a world config); the bin's walls and
    floor grown by ``padding`` on every side (``planning.bin_padding``: a drop pose that left the
    upper arm 1.9 mm from a wall pressed on it at 670 N in the simulator, whose links are convex
    hulls of the meshes planned with, as a real arm's calibration is a few mm off its model)."""
    """The table slab (top at ``table_top_z``), floor, robot pedestal and the bin's floor and walls."""
    x0, x1, y0, y1 = p.table_extent  # type: ignore[attr-defined]
    top = float(p.table_top_z)  # type: ignore[attr-defined]
    th = 0.05
    T = np.eye(4)
    T[:3, 3] = [(x0 + x1) / 2, (y0 + y1) / 2, top - th / 2]
    scene.add_box("table", (x1 - x0, y1 - y0, th), T)
    floor_z = top - float(p.floor_depth)  # type: ignore[attr-defined]
    base = scene.kin.T_world_base[:3, 3]
    T = np.eye(4)
    T[:3, 3] = [base[0], base[1], floor_z - 0.005]  # under the arm, wherever the world's origin is
    scene.add_box("floor", (4.0, 4.0, 0.01), T)
    ps = float(p.pedestal_size)  # type: ignore[attr-defined]
    if ps > 0 and base[2] - floor_z > 0.01:
        T = np.eye(4)
        # the pedestal's top stays 1 cm under the base so the (static) base link never touches it
        T[:3, 3] = [base[0], base[1], (base[2] - 0.01 + floor_z) / 2]
        scene.add_box("pedestal", (ps, ps, base[2] - 0.01 - floor_z), T)
    cx, cy, cz = p.bin_center  # type: ignore[attr-defined]
    sx, sy, sz = p.bin_size  # type: ignore[attr-defined]
    w = p.bin_wall  # type: ignore[attr-defined]
    parts = {
        "bin_floor": ((sx, sy, w), (cx, cy, cz + w / 2)),
        "bin_wall_x0": ((w, sy, sz), (cx - sx / 2 + w / 2, cy, cz + sz / 2)),
        "bin_wall_x1": ((w, sy, sz), (cx + sx / 2 - w / 2, cy, cz + sz / 2)),
        "bin_wall_y0": ((sx, w, sz), (cx, cy - sy / 2 + w / 2, cz + sz / 2)),
        "bin_wall_y1": ((sx, w, sz), (cx, cy + sy / 2 - w / 2, cz + sz / 2)),
    }
    pad = 2.0 * float(padding)
    for name, (size, pos) in parts.items():
        T = np.eye(4)
        T[:3, 3] = pos
        scene.add_box(name, (size[0] + pad, size[1] + pad, size[2] + pad), T)
