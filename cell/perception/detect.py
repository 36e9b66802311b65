"""Frame(s) -> grasp candidates: the perceive + sample stages, timed, and their JSON form.

Used by ``cell detect`` and the benchmarks (the supervisor runs the same stages one by one, in
PERCEIVE and SAMPLE; a cell's PERCEIVE also leaves out its bin and the robot, which a cloud of one's
own knows nothing of: crop them away with the work area)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cell.config import CellConfig
from cell.config.perception import PerceptionConfig
from cell.grasping.gpg import sample_grasps
from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry
from cell.perception.pipeline import PerceptionResult, fuse
from cell.types import Grasp
from robots.types import CameraFrame, pos_quat_from_pose


@dataclass
class Detection:
    perception: PerceptionResult
    grasps: list[Grasp]
    timings: dict[str, float] = field(default_factory=dict)  # seconds: cloud, plane, normals, sampling, ...
    stats: dict[str, int] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.perception.ok


def detect(
    frames: Sequence[CameraFrame],
    pcfg: PerceptionConfig,
    cfg: CellConfig,
    rng: np.random.Generator,
    hand: HandGeometry = ROBOTIQ_2F85,
) -> Detection:
    """Perceive (one view or fused views), then sample candidates. Never raises for a bad scene:
    ``Detection.ok`` is False with ``perception.reason``."""
    import open3d  # noqa: F401  (imported outside the timed stages: it takes seconds the first time)

    t0 = time.perf_counter()
    res = fuse(frames, pcfg)
    timings = {f"perception.{k}": v for k, v in res.timings.items()}
    timings["perception"] = time.perf_counter() - t0
    if not res.ok:
        return Detection(res, [], timings, {})
    st: dict[str, int] = {}
    tm: dict[str, float] = {}
    grasps = sample_grasps(res.cloud, res.plane, hand, cfg.sampling, rng, timings=tm, stats=st, views=res.views)
    timings.update(tm)
    timings["total"] = time.perf_counter() - t0
    return Detection(res, grasps, timings, st)


def grasp_record(g: Grasp, include_points: bool = False) -> dict[str, Any]:
    pos, quat = pos_quat_from_pose(g.T_world_grasp)
    rec: dict[str, Any] = {
        "position": [round(float(v), 6) for v in pos],
        "quaternion_xyzw": [round(float(v), 8) for v in quat],
        "width": float(g.width),
        "points_in_closing_area": int(g.info.get("points_in_closing_area", 0)),
        "score": None if g.score is None else float(g.score),
        "pulled_back": float(g.info.get("pulled_back", 0.0)),
    }
    if include_points and g.points_in_hand is not None:
        rec["points_in_hand"] = np.round(np.asarray(g.points_in_hand, dtype=float), 5).tolist()
    return rec
