"""Write a detection (cloud, support plane, candidates) to a Rerun recording (.rrd)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry
from cell.types import FloatArray, Grasp


def hand_lines(T: FloatArray, hand: HandGeometry, width: float) -> list[FloatArray]:
    """A U-shaped gripper sketch (palm bar, two fingers, approach stem) in the world."""
    L, w = hand.finger_length, width
    g = [
        np.array([[L, -w / 2, 0.0], [0.0, -w / 2, 0.0], [0.0, w / 2, 0.0], [L, w / 2, 0.0]]),
        np.array([[0.0, 0.0, 0.0], [-0.04, 0.0, 0.0]]),
    ]
    return [p @ T[:3, :3].T + T[:3, 3] for p in g]


def _colour(score: float | None) -> list[int]:
    if score is None:
        return [40, 160, 255]
    s = float(np.clip(score, 0.0, 1.0))
    return [int(255 * (1 - s)), int(255 * s), 40]


def log_detection(rec: Any, det: Any, hand: HandGeometry = ROBOTIQ_2F85, max_points: int = 20000) -> None:
    import rerun as rr

    cloud = det.perception.cloud
    if len(cloud):
        step = max(1, len(cloud) // max_points)  # keep recordings small: log a subsample
        pts = cloud.points[::step]
        colors = None if cloud.colors is None else (np.asarray(cloud.colors)[::step] * 255).astype(np.uint8)
        rec.log("world/cloud", rr.Points3D(pts, colors=colors, radii=0.0015))
    scene = det.perception.scene_cloud
    if len(scene):
        step = max(1, len(scene) // max_points)
        rec.log("world/scene", rr.Points3D(scene.points[::step], colors=[150, 150, 150], radii=0.001))
    grasps: list[Grasp] = det.grasps
    strips, colours = [], []
    for g in grasps:
        c = _colour(g.score)
        for s in hand_lines(g.T_world_grasp, hand, g.width):
            strips.append(s)
            colours.append(c)
    if strips:
        rec.log("world/candidates", rr.LineStrips3D(strips, colors=colours, radii=0.0008))
        rec.log("world/candidate_origins", rr.Points3D(np.array([g.position for g in grasps]), radii=0.002))


def write_detection(path: str | Path, det: Any, app_id: str = "cell-detect") -> Path:
    """Save a recording with the detection; written to a temporary name, then renamed."""
    import rerun as rr

    from cell.fileio import atomic_path

    p = Path(path)
    with atomic_path(p) as tmp:
        rec = rr.RecordingStream(app_id, recording_id=app_id)
        rec.save(str(tmp))
        log_detection(rec, det)
        rec.flush()
        rec.disconnect()
    return p
