"""Object meshes for dataset generation: loading from an ObjectSpec, sanity checks, and fast
geometric queries (ray casts, closest points, inside tests) with smoothed surface normals."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from cell.grasping.hand import HandGeometry
from robots.types import FloatArray


class MeshRejected(ValueError):
    """A mesh unfit for grasp sampling; the message is the reason logged in the manifest."""


def _origin_matrix(el: ET.Element | None) -> FloatArray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    if el is None:
        return T
    xyz = [float(v) for v in el.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in el.get("rpy", "0 0 0").split()]
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    T[:3, 3] = xyz
    return T


def _mesh_file(filename: str, urdf: Path) -> Path:
    """A ``<mesh filename>`` as the loader reads it: absolute, or relative to the URDF's folder."""
    return Path(filename) if Path(filename).is_absolute() else urdf.parent / filename


def source_files(urdf: Path) -> list[Path]:
    """The files that define an object: its URDF, then every mesh file it names (visual and
    collision, in document order, once each). Only the URDF when it cannot be parsed: its bytes
    are then all there is to compare."""
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError):
        return [urdf]
    files = [urdf]
    for el in root.iter("mesh"):
        fn = el.get("filename", "")
        p = _mesh_file(fn, urdf) if fn else None
        if p is not None and p not in files:
            files.append(p)
    return files


def _geometry_mesh(geom: ET.Element, urdf: Path) -> trimesh.Trimesh:
    child = next(iter(geom), None)
    if child is None:
        raise MeshRejected(f"{urdf}: empty <geometry>")
    tag = child.tag
    if tag == "box":
        return trimesh.creation.box(extents=[float(v) for v in child.get("size", "").split()])
    if tag == "cylinder":
        # fine sections so that the normals of the round side are accurate
        return trimesh.creation.cylinder(
            radius=float(child.get("radius", "0")), height=float(child.get("length", "0")), sections=96
        )
    if tag == "sphere":
        return trimesh.creation.icosphere(subdivisions=4, radius=float(child.get("radius", "0")))
    if tag == "mesh":
        p = _mesh_file(child.get("filename", ""), urdf)
        try:
            loaded = trimesh.load(p, force="mesh", process=False)
        except Exception as exc:  # a reader's own error (a face index past the vertices: IndexError)
            raise MeshRejected(f"{p}: cannot be read as a mesh ({type(exc).__name__}: {exc})") from None
        if not isinstance(loaded, trimesh.Trimesh):
            raise MeshRejected(f"{p}: not a triangle mesh")
        faces = np.asarray(loaded.faces)
        if faces.ndim != 2 or faces.shape[1] != 3:  # a face of two indices: no triangles to sample
            raise MeshRejected(f"{p}: cannot be read as a mesh (faces of shape {faces.shape}, not N x 3)")
        scale = [float(v) for v in child.get("scale", "1 1 1").split()]
        loaded.apply_scale(scale if len(scale) == 3 else scale[0])
        return loaded
    raise MeshRejected(f"{urdf}: unsupported geometry <{tag}>")


def load_object_mesh(urdf: Path, scale: float = 1.0) -> trimesh.Trimesh:
    """The object's surface in its URDF link frame: the visual geometry (the precise one: YCB's
    16k scan rather than its coarse convex pieces), falling back to the collision geometry."""
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as exc:
        raise MeshRejected(f"{urdf}: cannot parse ({exc})") from None
    parts: list[trimesh.Trimesh] = []
    for kind in ("visual", "collision"):
        for el in root.findall(f"link/{kind}"):
            geom = el.find("geometry")
            if geom is None:
                continue
            m = _geometry_mesh(geom, urdf)
            m.apply_transform(_origin_matrix(el.find("origin")))
            parts.append(m)
        if parts:
            break
    if not parts:
        raise MeshRejected(f"{urdf}: no visual or collision geometry")
    mesh = trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]
    if scale != 1.0:
        mesh.apply_scale(scale)
    return mesh


def _edge_use(m: trimesh.Trimesh) -> np.ndarray:
    _, counts = np.unique(m.edges_sorted, axis=0, return_counts=True)
    return counts


def _edge_summary(m: trimesh.Trimesh) -> str:
    c = _edge_use(m)
    return f"{int((c == 1).sum())} open edges, {int((c > 2).sum())} non-manifold of {len(c)}"


def _closed_but_nonmanifold(m: trimesh.Trimesh, max_fraction: float = 1e-3) -> bool:
    """No open edge, consistent winding, and only a handful of edges shared by more than two
    faces (YCB scans: 1-3 of 24.5k, where two sheets touch). Rays and inside tests treat such
    a surface as closed, so it serves grasp sampling although trimesh calls it not watertight."""
    c = _edge_use(m)
    return bool((c == 1).sum() == 0 and (c > 2).sum() <= max(3, max_fraction * len(c)) and m.is_winding_consistent)


def prepare_mesh(
    mesh: trimesh.Trimesh,
    hand: HandGeometry,
    *,
    require_watertight: bool = True,
    max_extent: float = 0.5,
    min_extent: float = 0.005,
) -> trimesh.Trimesh:
    """Merge texture-seam duplicates, drop degenerate faces, then check the mesh; raise
    MeshRejected with the reason."""
    m = trimesh.Trimesh(vertices=np.asarray(mesh.vertices), faces=np.asarray(mesh.faces), process=True)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    m.update_faces(m.nondegenerate_faces())
    m.remove_unreferenced_vertices()
    if len(m.faces) < 4 or m.area <= 0:
        raise MeshRejected("degenerate mesh (fewer than 4 faces or zero area)")
    closed = m.is_watertight
    if not closed:
        trimesh.repair.fill_holes(m)
        closed = m.is_watertight or _closed_but_nonmanifold(m)
    if require_watertight and not closed:
        raise MeshRejected(f"not watertight after merging vertices and filling holes ({_edge_summary(m)})")
    if closed and m.volume < 0:
        m.invert()
    obb = np.sort(m.bounding_box_oriented.primitive.extents)
    if obb[0] < min_extent:
        raise MeshRejected(f"degenerate: thinnest side {obb[0] * 1e3:.1f} mm < {min_extent * 1e3:.1f} mm")
    if obb[2] > max_extent:
        raise MeshRejected(f"too large: longest side {obb[2]:.3f} m > {max_extent:.3f} m")
    if obb[0] > hand.max_width:
        raise MeshRejected(
            f"too large for the gripper: thinnest side {obb[0] * 1e3:.1f} mm > stroke {hand.max_width * 1e3:.1f} mm"
        )
    return m


@dataclass
class MeshQuery:
    """Ray casts, closest points and inside tests on one mesh (open3d's Embree scene), with
    per-face normals averaged over a small radius (scan noise would otherwise dominate the
    friction-cone test)."""

    mesh: trimesh.Trimesh
    normals: FloatArray  # (F, 3) smoothed outward face normals
    bounding_radius: float  # m, max distance of a vertex from the centroid

    @classmethod
    def build(cls, mesh: trimesh.Trimesh, smoothing_radius: float = 0.002) -> MeshQuery:
        import open3d as o3d

        fn = np.asarray(mesh.face_normals, dtype=float)
        if smoothing_radius > 0:
            from scipy.spatial import cKDTree

            cent = np.asarray(mesh.triangles_center)
            area = np.asarray(mesh.area_faces)
            tree = cKDTree(cent)
            pairs = tree.query_pairs(smoothing_radius, output_type="ndarray")
            acc = fn * area[:, None]
            if len(pairs):
                np.add.at(acc, pairs[:, 0], fn[pairs[:, 1]] * area[pairs[:, 1], None])
                np.add.at(acc, pairs[:, 1], fn[pairs[:, 0]] * area[pairs[:, 0], None])
            norm = np.linalg.norm(acc, axis=1, keepdims=True)
            fn = np.where(norm > 1e-12, acc / np.maximum(norm, 1e-12), fn)
        q = cls(mesh, fn, float(np.max(np.linalg.norm(mesh.vertices - mesh.centroid, axis=1))))
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)), o3d.core.Tensor(np.asarray(mesh.faces, np.uint32))
        )
        q._scene = scene  # type: ignore[attr-defined]
        q._o3d = o3d  # type: ignore[attr-defined]
        return q

    def cast(self, origins: FloatArray, dirs: FloatArray) -> tuple[FloatArray, np.ndarray]:
        """Distance to the first hit along each ray (inf on a miss) and the face hit (-1)."""
        rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
        out = self._scene.cast_rays(self._o3d.core.Tensor(rays))  # type: ignore[attr-defined]
        t = out["t_hit"].numpy().astype(float)
        f = out["primitive_ids"].numpy().astype(np.int64)
        f[~np.isfinite(t)] = -1
        return t, f

    def closest(self, points: FloatArray) -> tuple[FloatArray, np.ndarray]:
        out = self._scene.compute_closest_points(  # type: ignore[attr-defined]
            self._o3d.core.Tensor(np.asarray(points, np.float32))
        )
        return out["points"].numpy().astype(float), out["primitive_ids"].numpy().astype(np.int64)

    def inside(self, points: FloatArray) -> np.ndarray:
        occ = self._scene.compute_occupancy(  # type: ignore[attr-defined]
            self._o3d.core.Tensor(np.asarray(points, np.float32))
        )
        return occ.numpy().astype(bool)

    def sample_surface(self, n: int, rng: np.random.Generator) -> tuple[FloatArray, np.ndarray]:
        """n points uniform by area (deterministic for the generator) and their faces."""
        area = np.asarray(self.mesh.area_faces)
        faces = rng.choice(len(area), size=n, p=area / area.sum())
        tri = np.asarray(self.mesh.triangles)[faces]
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
        return pts, faces
