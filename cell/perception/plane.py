"""Support-plane detection: open3d RANSAC, checked to be a table (horizontal, big enough)."""

from __future__ import annotations

import numpy as np

from cell.config.perception import PerceptionConfig
from cell.types import PlaneModel
from robots.types import FloatArray


def find_support_plane(
    points: FloatArray, cfg: PerceptionConfig, up: FloatArray | None = None
) -> tuple[PlaneModel | None, np.ndarray | None, str | None]:
    """(plane with normal up, inlier mask, None) or (None, None, reason)."""
    import open3d as o3d

    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=float)
    n = len(points)
    need = max(cfg.plane_min_points, 3)
    if n < need:
        return None, None, f"too few points for a support plane ({n} < {need})"
    o3d.utility.random.seed(cfg.seed)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points)))
    try:
        coeffs, inliers = pcd.segment_plane(
            distance_threshold=cfg.plane_distance, ransac_n=3, num_iterations=cfg.plane_iterations
        )
    except RuntimeError as exc:  # open3d raises on degenerate input
        return None, None, f"plane fit failed: {exc}"
    a, b, c, d = (float(v) for v in coeffs)
    normal = np.array([a, b, c])
    norm = float(np.linalg.norm(normal))
    if norm < 1e-12 or len(inliers) < 3:
        return None, None, "plane fit found no plane"
    normal, d = normal / norm, d / norm
    # open3d's RANSAC runs in parallel and is not repeatable to the last digit; a least-squares
    # refit on the inliers (twice) makes the plane a deterministic function of the cloud
    for _ in range(2):
        near = np.abs(points @ normal + d) <= cfg.plane_distance
        if np.count_nonzero(near) < 3:
            break
        centroid = points[near].mean(axis=0)
        _, _, vt = np.linalg.svd(points[near] - centroid, full_matrices=False)
        refit = vt[2] if vt[2] @ normal >= 0.0 else -vt[2]
        normal, d = refit, float(-refit @ centroid)
    inliers = np.flatnonzero(np.abs(points @ normal + d) <= cfg.plane_distance)
    if normal @ up < 0.0:
        normal, d = -normal, -d
    tilt = float(np.degrees(np.arccos(np.clip(normal @ up, -1.0, 1.0))))
    if tilt > cfg.plane_max_tilt_deg:
        return None, None, f"no table seen: the largest plane is tilted {tilt:.0f} deg from horizontal"
    if len(inliers) < max(need, cfg.plane_min_fraction * n):
        return None, None, f"no table seen: the largest plane has only {len(inliers)} of {n} points"
    plane = PlaneModel(normal=normal, d=d)
    if cfg.expected_plane_height is not None:
        # height of the plane above the world origin along z (normal nearly vertical)
        height = -d / normal[2]
        if abs(height - cfg.expected_plane_height) > cfg.plane_height_tolerance:
            return (
                None,
                None,
                (f"no table seen: plane at z = {height:.3f} m, expected {cfg.expected_plane_height:.3f} m"),
            )
    mask = np.zeros(n, dtype=bool)
    mask[np.asarray(inliers, dtype=np.int64)] = True
    return plane, mask, None
