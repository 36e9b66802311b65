"""``cell.detect_grasps``: grasp candidates on a cloud of your own, by the pipeline a run uses
(the table as a RANSAC plane or given, GPG with the paper's support-surface changes, a scorer).

Conventions (docs/own-cloud.md): grasps come back in the *world* frame, z up, metres, the table a
horizontal plane. Give points in that frame, or in the camera's optical frame (x right, y down,
z forward) with the camera's pose ``T_world_camera``. Give the units (``m``, ``cm``, ``mm``): a cloud
said to be in metres that spans more than 10 m is refused as the likely millimetres.

Each grasp's pose is the hand frame of ``cell.types.Grasp``: x = approach, y = closing direction,
z = x cross y, origin at the bottom centre of the hand between the finger roots; ``width`` is the
opening (m) it closes from; ``score`` the scorer's (None with ``scorer="none"``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cell.detection.inputs import as_points, check_pose, to_world
from cell.errors import UserError

SCORERS = ("none", "pointnetgpd", "gpd", "antipodal", "random")
VIEW_HEIGHT = 1.0  # m: without a viewpoint, normals face a camera this far above the cloud's centre


@dataclass
class GraspDetection:
    """What ``detect_grasps`` found. ``detection`` is a ``cell.perception.detect.Detection``
    (cloud, plane, candidates) as ``cell detect`` makes on a simulated scene."""

    detection: Any
    table_found: bool  # True: the table plane came from RANSAC; False: given as table_height
    viewpoint: np.ndarray
    scorer: str
    dropped_points: int = 0  # input rows with a NaN or an infinite coordinate, left out

    @property
    def ok(self) -> bool:
        return bool(self.detection.ok)

    @property
    def grasps(self) -> list[Any]:
        return self.detection.grasps

    def to_json(self, include_points: bool = False) -> dict[str, Any]:
        """The grasps as JSON: frame, units, table, and per grasp position, quaternion (x, y, z, w),
        4 x 4 pose, width and score; sorted by score when scored."""
        from cell.perception.detect import grasp_record

        det, plane = self.detection, self.detection.perception.plane
        grasps = sorted(det.grasps, key=lambda g: -1.0 if g.score is None else -float(g.score))
        rows = []
        for g in grasps:
            rec = grasp_record(g, include_points=include_points)
            rec["pose"] = np.round(np.asarray(g.T_world_grasp, dtype=float), 8).tolist()
            rows.append(rec)
        return {
            "ok": det.ok,
            "reason": det.perception.reason,
            "frame": "world (z up)",
            "units": "m",
            "grasp_frame": "x approach, y closing, z = x cross y; origin at the hand's bottom centre",
            "table": None
            if plane is None
            else {
                "normal": plane.normal.tolist(),
                "d": float(plane.d),
                "height": float(-plane.d / plane.normal[2]),
                "found": self.table_found,
            },
            "viewpoint": self.viewpoint.tolist(),
            "scorer": self.scorer,
            "cloud_points": len(det.perception.cloud),
            "dropped_points": self.dropped_points,
            "timings_s": {k: round(v, 5) for k, v in det.timings.items()},
            "grasps": rows,
        }


def _config(config: Any) -> Any:
    from cell.config import CellConfig

    if config is None:
        return CellConfig()
    if not isinstance(config, CellConfig):
        raise UserError(
            "config must be a cell.config.CellConfig (e.g. cell.config.load_config('my.toml')), "
            f"got {type(config).__name__}"
        )
    return config


def _checked_options(table_height: Any, crop: Any, seed: Any) -> tuple[Any, Any]:
    """(table_height, crop) as numbers, or a UserError naming the argument."""
    if table_height is not None:
        try:
            table_height = float(table_height)
        except (TypeError, ValueError):
            raise UserError(f"table_height must be a number (m), got {table_height!r}") from None
        if not math.isfinite(table_height):
            raise UserError(f"table_height must be finite (m), got {table_height}")
    if crop is not None:
        try:
            lo, hi = (np.asarray(c, dtype=float) for c in crop)
        except (TypeError, ValueError):
            raise UserError(f"crop must be (lower, upper) corners of 3 numbers each, got {crop!r}") from None
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise UserError(f"crop must be (lower, upper) corners of 3 finite numbers each, got {crop!r}")
        if not np.all(lo < hi):
            raise UserError(f"crop: each lower corner must be below the upper one, got {lo.tolist()}, {hi.tolist()}")
        crop = (lo, hi)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise UserError(f"seed must be an integer >= 0, got {seed!r}")
    return table_height, crop


def _colors(colors: Any, n: int) -> np.ndarray | None:
    if colors is None:
        return None
    try:
        cols = np.asarray(colors, dtype=float)
    except (TypeError, ValueError):
        raise UserError(f"colors must be N x 3 numbers in 0-1, got {type(colors).__name__}") from None
    if cols.ndim != 2 or cols.shape[1] != 3:
        raise UserError(f"colors must be N x 3 (0-1), got shape {cols.shape}")
    if len(cols) != n:
        raise UserError(f"colors: {len(cols)} rows for {n} points")
    return cols


def _viewpoint(points: np.ndarray, viewpoint: Sequence[float] | None, T_world_camera: Any) -> np.ndarray:
    if viewpoint is not None:
        v = np.asarray(viewpoint, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise UserError(f"viewpoint must be 3 finite numbers (m, world frame), got {viewpoint!r}")
        return v
    if T_world_camera is not None:
        return check_pose(T_world_camera, "T_world_camera")[:3, 3].copy()
    centre = points.mean(axis=0) if len(points) else np.zeros(3)
    return centre + [0.0, 0.0, VIEW_HEIGHT]


def perceive_points(
    points: np.ndarray,
    colors: np.ndarray | None,
    viewpoint: np.ndarray,
    pcfg: Any,
    table_height: float | None = None,
    crop: tuple[Sequence[float], Sequence[float]] | None = None,
) -> Any:
    """World points -> a ``PerceptionResult`` with the stages of ``cell.perception.pipeline``:
    crop, voxel grid, support plane (RANSAC, or z = ``table_height``), table removed, normals
    toward ``viewpoint``."""
    import open3d as o3d

    from cell.perception.pipeline import PerceptionResult, with_normals
    from cell.perception.plane import find_support_plane
    from cell.types import PlaneModel, PointCloud

    def _fail(reason: str, scene: Any, timings: dict, counts: dict, plane: Any = None, cloud: Any = None) -> Any:
        empty = PointCloud(points=np.zeros((0, 3)), normals=np.zeros((0, 3)))
        return PerceptionResult(False, reason, empty if cloud is None else cloud, plane, scene, timings, counts)

    timings: dict[str, float] = {}
    counts: dict[str, int] = {}
    t0 = time.perf_counter()
    if crop is not None:
        lo, hi = np.asarray(crop[0], dtype=float), np.asarray(crop[1], dtype=float)
        keep = np.all((points >= lo) & (points <= hi), axis=1)
        points, colors = points[keep], None if colors is None else colors[keep]
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points)))
    if colors is not None and len(colors) == len(points):
        pcd.colors = o3d.utility.Vector3dVector(np.clip(np.asarray(colors, dtype=float), 0.0, 1.0))
    if pcfg.voxel_size > 0.0 and len(points):
        pcd = pcd.voxel_down_sample(pcfg.voxel_size)
    scene = PointCloud(
        points=np.asarray(pcd.points).copy(),
        colors=np.asarray(pcd.colors).copy() if pcd.has_colors() else None,
        viewpoints=viewpoint[None],
    )
    counts["work_area"] = len(scene)
    timings["cloud"] = time.perf_counter() - t0
    if not len(scene):
        return _fail("empty cloud: no points (inside the crop box)", scene, timings, counts)
    t1 = time.perf_counter()
    if table_height is not None:
        plane, why = PlaneModel(normal=np.array([0.0, 0.0, 1.0]), d=-float(table_height)), None
    else:
        plane, _, why = find_support_plane(scene.points, pcfg)
    timings["plane"] = time.perf_counter() - t1
    if plane is None:
        return _fail(why or "no table seen", scene, timings, counts, cloud=scene)
    t2 = time.perf_counter()
    objects = scene.select(plane.signed_distance(scene.points) > pcfg.remove_margin)
    objects = with_normals(objects, pcfg)
    timings["normals"] = time.perf_counter() - t2
    scene.normals = np.tile(plane.normal, (len(scene), 1))
    counts["objects"] = len(objects)
    if len(objects) < pcfg.min_points:
        reason = f"empty cloud: {len(objects)} points above the table (need {pcfg.min_points})"
        return _fail(reason, scene, timings, counts, plane=plane, cloud=objects)
    return PerceptionResult(True, None, objects, plane, scene, timings, counts)


def detect_grasps(
    points: Any,
    *,
    frame: str = "world",
    units: str = "m",
    T_world_camera: Any = None,
    colors: Any = None,
    table_height: float | None = None,
    viewpoint: Sequence[float] | None = None,
    crop: tuple[Sequence[float], Sequence[float]] | None = None,
    scorer: str = "pointnetgpd",
    config: Any = None,
    seed: int = 0,
) -> GraspDetection:
    """Grasp candidates on your own cloud, scored.

    points: N x 3 array. frame: "world" (z up, the table horizontal) or "camera" (the optical frame:
    x right, y down, z forward) with T_world_camera, the camera's 4 x 4 pose in the world
    (translation in metres; with world-frame points it only says where they were seen from).
    units: "m", "cm" or "mm" (converted; a "m" cloud spanning more than 10 m is refused as the
    likely millimetres). colors: N x 3 in 0-1, optional.
    table_height: the table's z in the world (m); None finds the table by RANSAC (it must be the
    largest plane, within ``perception.plane_max_tilt_deg`` of horizontal). viewpoint: where the
    points were seen from (world, m), to orient normals; default the camera's position, or 1 m
    above the cloud's centre. crop: (lower, upper) corners of a world box to keep (m).
    scorer: pointnetgpd, gpd, antipodal, random or none. config: a ``cell.config.CellConfig``
    (its perception, sampling and scoring sections). seed: the sampler's.

    Returns a ``GraspDetection``: ``.grasps`` (``cell.types.Grasp``: ``T_world_grasp``, ``width``,
    ``score``), ``.ok``, ``.to_json()``. Never raises for a scene without a table or objects
    (``ok`` is False with the reason); raises ``cell.errors.UserError`` for bad input.
    """
    from cell.grasping.gpg import sample_grasps
    from cell.grasping.hand import ROBOTIQ_2F85
    from cell.perception.detect import Detection

    if scorer not in SCORERS:
        raise UserError(f"unknown scorer {scorer!r}; choose from {', '.join(SCORERS)}")
    cfg = _config(config)
    table_height, crop = _checked_options(table_height, crop, seed)
    raw = as_points(points)
    world = to_world(raw, frame, units, T_world_camera)
    cols = _colors(colors, len(raw))
    if cols is not None:
        cols = cols[np.all(np.isfinite(raw), axis=1)]
    view = _viewpoint(world, viewpoint, T_world_camera)
    t0 = time.perf_counter()
    res = perceive_points(world, cols, view, cfg.perception, table_height, crop)
    timings = {f"perception.{k}": v for k, v in res.timings.items()}
    timings["perception"] = time.perf_counter() - t0
    grasps, stats = [], {}
    if res.ok:
        tm: dict[str, float] = {}
        grasps = sample_grasps(
            res.cloud, res.plane, ROBOTIQ_2F85, cfg.sampling, np.random.default_rng(seed), timings=tm, stats=stats
        )
        timings.update(tm)
    if grasps and scorer != "none":
        from cell.scoring import make_scorer

        t1 = time.perf_counter()
        for g, s in zip(grasps, make_scorer(scorer, cfg.scoring)(grasps, res.cloud), strict=True):
            g.score = float(s)
        timings["scoring"] = time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t0
    dropped = int(np.count_nonzero(~np.all(np.isfinite(raw), axis=1)))
    return GraspDetection(Detection(res, grasps, timings, stats), table_height is None, view, scorer, dropped)
