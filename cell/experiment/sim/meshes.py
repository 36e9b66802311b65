"""Meshes of simulated bodies for the recording: each object's visual mesh as PyBullet loaded it
(the URDF's mesh scale, global scaling and visual origin applied), expressed in the frame whose pose
``getBasePositionAndOrientation`` reports, decimated so that a round's objects cost little on disk.

Models are cached by (file, scale, origin): a run that draws the same objects every round loads
and decimates each once.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pybullet as p

from cell.types import SceneMesh
from robots.sim.world import SimWorld

MAX_TRIANGLES = 1500  # per object: enough to recognise it, ~25 kB each
PALETTE = (
    (230, 159, 0),
    (86, 180, 233),
    (0, 158, 115),
    (240, 228, 66),
    (0, 114, 178),
    (213, 94, 0),
    (204, 121, 167),
    (160, 160, 160),
)


def _quat_matrix(q: tuple[float, ...]) -> np.ndarray:
    return np.asarray(p.getMatrixFromQuaternion(q), dtype=float).reshape(3, 3)


@lru_cache(maxsize=256)
def _load(path: str, scale: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int] | None]:
    """(vertices scaled, triangles, mean texture colour or None) of a mesh file, decimated."""
    import open3d as o3d
    import trimesh

    mesh = trimesh.load(path, force="mesh", process=False)
    color = None
    try:  # a textured model (YCB): its mean colour, so the object is recognisable
        rgb = np.asarray(mesh.visual.to_color().vertex_colors)[:, :3]
        if len(rgb) and rgb.std() > 1.0:
            color = tuple(int(c) for c in rgb.mean(axis=0))
    except (AttributeError, ValueError):
        pass
    v = np.asarray(mesh.vertices, dtype=float) * np.asarray(scale)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) > MAX_TRIANGLES:
        m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
        m = m.simplify_quadric_decimation(target_number_of_triangles=MAX_TRIANGLES)
        v, f = np.asarray(m.vertices), np.asarray(m.triangles)
    return v.astype(np.float32), f.astype(np.int32), color


def body_mesh(world: SimWorld, body_id: int, name: str, fallback: tuple[int, int, int]) -> SceneMesh | None:
    """The visual mesh(es) of a body's base link in the frame of its reported base pose; None for
    a body drawn without mesh files (primitives)."""
    shapes = [s for s in p.getVisualShapeData(body_id, physicsClientId=world.client) if s[1] == -1]
    # the reported base pose is the inertial frame; visual origins are given relative to the link frame
    inertial = p.getDynamicsInfo(body_id, -1, physicsClientId=world.client)
    T_link_inertial = np.eye(4)
    T_link_inertial[:3, :3], T_link_inertial[:3, 3] = _quat_matrix(inertial[4]), inertial[3]
    T_inertial_link = np.linalg.inv(T_link_inertial)
    verts, tris, color = [], [], None
    n = 0
    for s in shapes:
        if s[2] != p.GEOM_MESH or not s[4]:
            continue
        v, f, tex = _load(s[4].decode(), tuple(float(x) for x in s[3]))
        T = T_inertial_link.copy()
        T[:3, :3] = T_inertial_link[:3, :3] @ _quat_matrix(s[6])
        T[:3, 3] = T_inertial_link[:3, :3] @ np.asarray(s[5]) + T_inertial_link[:3, 3]
        verts.append(v @ T[:3, :3].T + T[:3, 3])
        tris.append(f + n)
        n += len(v)
        rgba = s[7]
        color = color or tex or (None if min(rgba[:3]) > 0.99 else tuple(int(255 * c) for c in rgba[:3]))
    if not verts:
        return None
    return SceneMesh(name, np.vstack(verts).astype(np.float32), np.vstack(tris).astype(np.int32), color or fallback)


def object_meshes(world: SimWorld) -> list[SceneMesh]:
    """The scene's objects, in the order the world holds them."""
    out = []
    for i, o in enumerate(world.objects):
        m = body_mesh(world, o.body_id, o.name, PALETTE[i % len(PALETTE)])
        if m is not None:
            out.append(m)
    return out


def box_mesh(name: str, half: np.ndarray, center: np.ndarray, color: tuple[int, int, int]) -> SceneMesh:
    """An axis-aligned box as 12 triangles."""
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    v = corners * np.asarray(half) + np.asarray(center)
    faces = [
        (0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
        (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3),
    ]  # fmt: skip
    return SceneMesh(name, v.astype(np.float32), np.array(faces, dtype=np.int32), color)


def bin_mesh(world: SimWorld) -> tuple[SceneMesh, np.ndarray]:
    """The drop-off bin (floor and four walls, as the world builds it) and its pose."""
    geo = world.config.world
    ox, oy, oz = geo.bin_size
    t = geo.bin_wall
    parts = [
        ((ox / 2, oy / 2, t / 2), (0, 0, t / 2)),
        ((t / 2, oy / 2, oz / 2), (ox / 2 - t / 2, 0, oz / 2)),
        ((t / 2, oy / 2, oz / 2), (-ox / 2 + t / 2, 0, oz / 2)),
        ((ox / 2, t / 2, oz / 2), (0, oy / 2 - t / 2, oz / 2)),
        ((ox / 2, t / 2, oz / 2), (0, -oy / 2 + t / 2, oz / 2)),
    ]
    boxes = [box_mesh("bin", np.array(h), np.array(c), (51, 89, 178)) for h, c in parts]
    v = np.vstack([b.vertices for b in boxes])
    f = np.vstack([b.triangles + 8 * i for i, b in enumerate(boxes)])
    return SceneMesh("bin", v, f, (51, 89, 178)), np.asarray(world.bin_pose, dtype=float)


def table_mesh(world: SimWorld) -> tuple[SceneMesh, np.ndarray]:
    """The table top as a thin box (its top face at the table height) and an identity pose."""
    x0, x1, y0, y1 = world.config.world.table_extent
    top = float(world.table_height)
    half = np.array([(x1 - x0) / 2, (y1 - y0) / 2, 0.01])
    return box_mesh("table", half, np.array([(x0 + x1) / 2, (y0 + y1) / 2, top - 0.01]), (184, 153, 115)), np.eye(4)
