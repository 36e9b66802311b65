"""Synthetic depth frames rendered in code (open3d ray casting): tests and benchmarks that need a
camera view of known geometry without the simulator."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from robots.types import CameraFrame, CameraIntrinsics, FloatArray


def look_at(eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0.0, 0.0, 1.0)) -> FloatArray:
    """T_world_camera of an optical frame (z forward, x right, y down) at ``eye`` looking at ``target``."""
    eye_a, tgt = np.asarray(eye, float), np.asarray(target, float)
    z = tgt - eye_a
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    if np.linalg.norm(x) < 1e-9:  # looking straight down: pick any horizontal x
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye_a
    return T


def intrinsics(width: int = 640, height: int = 480, fov_y_deg: float = 42.5) -> CameraIntrinsics:
    f = 0.5 * height / np.tan(np.radians(fov_y_deg) / 2.0)
    return CameraIntrinsics(width=width, height=height, fx=f, fy=f, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0)


def render(meshes: Sequence[object], k: CameraIntrinsics, T_world_camera: FloatArray) -> CameraFrame:
    """Depth frame of trimesh meshes (world frame) seen by a pinhole camera; misses read 0."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        v = np.asarray(m.vertices, dtype=np.float32)  # type: ignore[attr-defined]
        f = np.asarray(m.faces, dtype=np.uint32)  # type: ignore[attr-defined]
        scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(f))
    u, v = np.meshgrid(np.arange(k.width, dtype=np.float64), np.arange(k.height, dtype=np.float64))
    dirs_cam = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1)  # z = 1
    R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    dirs = dirs_cam.reshape(-1, 3) @ R.T
    rays = np.hstack([np.broadcast_to(t, dirs.shape), dirs]).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    # direction has unit z in the camera frame, so t is the depth
    depth = np.where(np.isfinite(hit), hit, 0.0).reshape(k.height, k.width).astype(np.float32)
    rgb = np.full((k.height, k.width, 3), 128, dtype=np.uint8)
    return CameraFrame(
        rgb=rgb,
        depth=depth,
        intrinsics=k,
        T_world_camera=np.asarray(T_world_camera, float),
        timestamp=0.0,
        camera_name="synthetic",
    )


def table_scene(objects: Sequence[str] = ("box", "cylinder"), table_z: float = 0.0) -> list[object]:
    """Trimesh meshes: a 0.6 m table top (top face at ``table_z``) and simple objects on it.

    'box': 50 x 40 x 60 mm at (0.45, -0.07); 'cylinder': r 30 mm, h 80 mm at (0.55, 0.08);
    'lowbox': 60 x 60 x 30 mm at (0.5, 0.0)."""
    import trimesh

    def placed(mesh: trimesh.Trimesh, x: float, y: float, h: float) -> trimesh.Trimesh:
        mesh.apply_translation([x, y, table_z + h / 2.0])
        return mesh

    out: list[object] = []
    table = trimesh.creation.box(extents=[0.6, 0.6, 0.02])
    table.apply_translation([0.5, 0.0, table_z - 0.01])
    out.append(table)
    for name in objects:
        if name == "box":
            out.append(placed(trimesh.creation.box(extents=[0.05, 0.04, 0.06]), 0.45, -0.07, 0.06))
        elif name == "cylinder":
            out.append(placed(trimesh.creation.cylinder(radius=0.03, height=0.08, sections=64), 0.55, 0.08, 0.08))
        elif name == "lowbox":
            out.append(placed(trimesh.creation.box(extents=[0.06, 0.06, 0.03]), 0.5, 0.0, 0.03))
        else:
            raise ValueError(f"unknown synthetic object {name!r} (box, cylinder, lowbox)")
    return out


def box_cloud(
    center: Sequence[float],
    size: Sequence[float],
    spacing: float = 0.003,
    viewpoint: Sequence[float] | None = None,
    bottom: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """Points and outward normals on an axis-aligned box's faces (those facing ``viewpoint``
    when given; never the bottom face unless ``bottom``), on a grid of ``spacing``."""
    c, s = np.asarray(center, float), np.asarray(size, float)
    pts, nrm = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            if axis == 2 and sign < 0 and not bottom:
                continue
            n = np.zeros(3)
            n[axis] = sign
            face_c = c + n * s / 2
            if viewpoint is not None and n @ (np.asarray(viewpoint, float) - face_c) <= 0:
                continue
            a, b = [i for i in range(3) if i != axis]
            ga = np.arange(-s[a] / 2, s[a] / 2 + 1e-9, spacing)
            gb = np.arange(-s[b] / 2, s[b] / 2 + 1e-9, spacing)
            A, B = np.meshgrid(ga, gb, indexing="ij")
            P = np.tile(face_c, (A.size, 1))
            P[:, a] += A.ravel()
            P[:, b] += B.ravel()
            pts.append(P)
            nrm.append(np.tile(n, (A.size, 1)))
    return np.vstack(pts), np.vstack(nrm)


def cylinder_cloud(
    center_xy: Sequence[float],
    radius: float,
    height: float,
    base_z: float = 0.0,
    spacing: float = 0.003,
    viewpoint: Sequence[float] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Points and outward normals on an upright cylinder's side and top (facing ``viewpoint``)."""
    cx, cy = float(center_xy[0]), float(center_xy[1])
    n_around = max(int(np.ceil(2 * np.pi * radius / spacing)), 8)
    th = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    zs = np.arange(base_z, base_z + height + 1e-9, spacing)
    TH, Z = np.meshgrid(th, zs, indexing="ij")
    side_n = np.stack([np.cos(TH).ravel(), np.sin(TH).ravel(), np.zeros(TH.size)], axis=1)
    side_p = np.stack([cx + radius * side_n[:, 0], cy + radius * side_n[:, 1], Z.ravel()], axis=1)
    g = np.arange(-radius, radius + 1e-9, spacing)
    X, Y = np.meshgrid(g, g, indexing="ij")
    inside = np.hypot(X, Y) <= radius
    top_p = np.stack([cx + X[inside], cy + Y[inside], np.full(inside.sum(), base_z + height)], axis=1)
    top_n = np.tile([0.0, 0.0, 1.0], (len(top_p), 1))
    P, N = np.vstack([side_p, top_p]), np.vstack([side_n, top_n])
    if viewpoint is not None:
        keep = np.sum(N * (np.asarray(viewpoint, float) - P), axis=1) > 0
        P, N = P[keep], N[keep]
    return P, N
