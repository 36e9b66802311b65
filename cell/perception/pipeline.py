"""Camera frame(s) -> object cloud (table removed, normals toward the camera) + support plane.

Nothing in here raises for bad scenes: an empty or all-invalid depth image, an empty work area or
a missing table give ``PerceptionResult(ok=False, reason=...)`` for the supervisor to act on.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cell.config.perception import PerceptionConfig
from cell.perception.backproject import frame_to_world_points
from cell.perception.fixtures import Region, outside
from cell.perception.plane import find_support_plane
from cell.types import DepthView, PlaneModel, PointCloud
from robots.types import CameraFrame


@dataclass
class PerceptionResult:
    ok: bool
    reason: str | None
    cloud: PointCloud  # objects only (table removed), normals toward the camera(s)
    plane: PlaneModel | None
    scene_cloud: PointCloud  # work-area cloud including the table (for collision checks)
    timings: dict[str, float] = field(default_factory=dict)  # seconds per step
    counts: dict[str, int] = field(default_factory=dict)
    views: tuple[DepthView, ...] = ()  # the captures the cloud came from (free-space checks)


def _empty() -> PointCloud:
    return PointCloud(points=np.zeros((0, 3)), normals=np.zeros((0, 3)))


def _fail(
    reason: str,
    scene: PointCloud | None,
    timings: dict[str, float],
    counts: dict[str, int],
    plane: PlaneModel | None = None,
    cloud: PointCloud | None = None,
) -> PerceptionResult:
    return PerceptionResult(
        ok=False,
        reason=reason,
        cloud=cloud if cloud is not None else _empty(),
        plane=plane,
        scene_cloud=scene if scene is not None else _empty(),
        timings=timings,
        counts=counts,
    )


def view_cloud(frame: CameraFrame, cfg: PerceptionConfig, fixtures: Sequence[Region] = ()) -> tuple[PointCloud, int]:
    """One view: back-projected, cropped to the work area less the ``fixtures`` (the bin:
    ``cell.perception.fixtures``), voxel-downsampled (no normals yet).

    Returns (cloud with ``viewpoints`` = the camera origin, number of valid depth pixels)."""
    import open3d as o3d

    d = np.asarray(frame.depth)
    n_valid = int(np.count_nonzero(np.isfinite(d) & (d > 0) & (d <= cfg.max_depth)))
    pts, idx = frame_to_world_points(frame, cfg.max_depth, box=(np.asarray(cfg.crop_min), np.asarray(cfg.crop_max)))
    if fixtures and len(pts):
        keep = outside(pts, fixtures)
        if not keep.all():
            pts, idx = pts[keep], idx[keep]
    eye = np.asarray(frame.T_world_camera, dtype=float)[:3, 3]
    if len(pts) == 0:
        return PointCloud(points=pts, viewpoints=eye[None]), n_valid
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    rgb = np.asarray(frame.rgb) if frame.rgb is not None else None
    if rgb is not None and rgb.ndim == 3 and rgb.shape[0] * rgb.shape[1] == frame.depth.size:
        pcd.colors = o3d.utility.Vector3dVector(rgb.reshape(-1, rgb.shape[-1])[idx, :3].astype(np.float64) / 255.0)
    if cfg.voxel_size > 0.0:
        pcd = pcd.voxel_down_sample(cfg.voxel_size)
    colors = np.asarray(pcd.colors).copy() if pcd.has_colors() else None
    return PointCloud(points=np.asarray(pcd.points).copy(), colors=colors, viewpoints=eye[None]), n_valid


def with_normals(cloud: PointCloud, cfg: PerceptionConfig) -> PointCloud:
    """Normals estimated on the cloud and oriented toward its (single) viewpoint."""
    import open3d as o3d

    n = len(cloud)
    if n < 3:
        return PointCloud(
            points=cloud.points, normals=np.zeros((n, 3)), colors=cloud.colors, viewpoints=cloud.viewpoints
        )
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=cfg.normal_radius, max_nn=cfg.normal_max_nn))
    eye = cloud.viewpoints[0] if cloud.viewpoints is not None else np.zeros(3)
    pcd.orient_normals_towards_camera_location(eye)
    return PointCloud(
        points=cloud.points, normals=np.asarray(pcd.normals).copy(), colors=cloud.colors, viewpoints=cloud.viewpoints
    )


def _merge(clouds: Sequence[PointCloud], voxel: float) -> PointCloud:
    """Concatenate views and voxel-downsample; oriented normals are averaged per voxel."""
    if len(clouds) == 1:
        return clouds[0]
    import open3d as o3d

    pts = np.vstack([c.points for c in clouds])
    views = np.vstack([c.viewpoints for c in clouds if c.viewpoints is not None])
    has_n = all(c.normals is not None for c in clouds)
    has_col = all(c.colors is not None for c in clouds)
    if voxel <= 0.0 or len(pts) == 0:
        return PointCloud(
            points=pts,
            normals=np.vstack([c.normals for c in clouds]) if has_n else None,
            colors=np.vstack([c.colors for c in clouds]) if has_col else None,
            viewpoints=views,
        )
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    if has_n:
        pcd.normals = o3d.utility.Vector3dVector(np.vstack([c.normals for c in clouds]))
    if has_col:
        pcd.colors = o3d.utility.Vector3dVector(np.vstack([c.colors for c in clouds]))
    pcd = pcd.voxel_down_sample(voxel)
    normals = None
    if has_n:
        normals = np.asarray(pcd.normals).copy()
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return PointCloud(
        points=np.asarray(pcd.points).copy(),
        normals=normals,
        colors=np.asarray(pcd.colors).copy() if has_col else None,
        viewpoints=views,
    )


def fuse(frames: Sequence[CameraFrame], cfg: PerceptionConfig, fixtures: Sequence[Region] = ()) -> PerceptionResult:
    """Several views -> one ("full") cloud; then the same plane removal as a single view.
    ``fixtures``: world boxes whose points are not objects (the bin), taken out of every view."""
    timings: dict[str, float] = {}
    counts: dict[str, int] = {}
    if len(frames) == 0:
        return _fail("no camera frames given", None, timings, counts)
    t0 = time.perf_counter()
    views: list[PointCloud] = []
    n_valid = 0
    for f in frames:
        try:
            c, nv = view_cloud(f, cfg, fixtures)
        except ValueError as exc:  # a malformed frame (shape mismatch) is a reason, not a crash
            return _fail(f"bad frame from camera {f.camera_name!r}: {exc}", None, timings, counts)
        except RuntimeError as exc:
            return _fail(f"cloud processing failed: {exc}", None, timings, counts)
        n_valid += nv
        views.append(c)
    counts["valid_depth"] = n_valid
    if n_valid == 0:
        timings["cloud"] = time.perf_counter() - t0
        return _fail("all depth readings are invalid (0 or NaN)", None, timings, counts)
    scene = _merge(views, cfg.voxel_size)
    counts["work_area"] = len(scene)
    timings["cloud"] = time.perf_counter() - t0
    if len(scene) == 0:
        return _fail("empty cloud: no depth readings inside the work area", scene, timings, counts)

    t1 = time.perf_counter()
    plane, _inliers, why = find_support_plane(scene.points, cfg)
    timings["plane"] = time.perf_counter() - t1
    if plane is None:
        return _fail(why or "no table seen", scene, timings, counts, cloud=scene)
    t2 = time.perf_counter()
    # normals per view (each oriented toward its own camera), on the object points only: the
    # table is most of the cloud and needs none
    object_views = []
    for v in views:
        if len(v) == 0:
            continue
        o = v.select(plane.signed_distance(v.points) > cfg.remove_margin)
        if len(o):
            object_views.append(with_normals(o, cfg))
    objects = _merge(object_views, cfg.voxel_size) if object_views else _empty()
    timings["normals"] = time.perf_counter() - t2
    scene.normals = np.tile(plane.normal, (len(scene), 1))  # table normals; object normals below
    dist = plane.signed_distance(scene.points)
    counts["objects"] = len(objects)
    counts["plane"] = int(np.count_nonzero(np.abs(dist) <= cfg.plane_distance))
    if len(objects) < cfg.min_points:
        return _fail(
            f"empty cloud: {len(objects)} points above the table (need {cfg.min_points})",
            scene,
            timings,
            counts,
            plane=plane,
            cloud=objects,
        )
    return PerceptionResult(
        ok=True,
        reason=None,
        cloud=objects,
        plane=plane,
        scene_cloud=scene,
        timings=timings,
        counts=counts,
        views=tuple(DepthView.of(f) for f in frames),
    )


def process_frame(frame: CameraFrame, cfg: PerceptionConfig, fixtures: Sequence[Region] = ()) -> PerceptionResult:
    """One view -> object cloud + support plane (see ``fuse`` for several)."""
    return fuse([frame], cfg, fixtures)
