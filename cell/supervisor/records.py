"""Plain-data summaries of grasps and plans for attempts.jsonl (JSON-safe, short)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cell.types import Grasp
from robots.types import ContactEvent, GripperResult, JointTrajectory, pos_quat_from_pose


@dataclass
class PlanResult:
    ok: bool
    plan: Any = None
    reason: str = ""
    trajectory: JointTrajectory | None = None  # the whole planned path, for the log
    opening: float | None = None  # m the jaws open to for the approach (None: fully open)
    drop: dict[str, Any] | None = None  # where the plan lets go (GraspPlan.drop)


@dataclass
class GraspExecution:
    completed: bool
    reason: str = ""
    gripper: GripperResult | None = None
    trajectories: dict[str, JointTrajectory] = field(default_factory=dict)  # executed, per stage
    sequence: list[str] = field(default_factory=list)  # stage names in the order they ran (arm and gripper)
    contact: ContactEvent | None = None  # where the guarded approach stopped
    closed_early: float | None = None  # m short of the grasp where it closed instead
    backed_off: bool = False  # backed off from a contact where the jaws did not straddle the target


def grasp_summary(grasp: Grasp, **extra: Any) -> dict[str, Any]:
    pos, quat = pos_quat_from_pose(np.asarray(grasp.T_world_grasp, dtype=float))
    out: dict[str, Any] = {
        "position": [round(float(v), 6) for v in pos],
        "quaternion_xyzw": [round(float(v), 6) for v in quat],
        "width": round(float(grasp.width), 6),
        "score": None if grasp.score is None else round(float(grasp.score), 6),
    }
    # what the sampler measured (m; seen_finger_face: the fraction seen free)
    for key in ("span", "depth", "seen_finger_face", "pad_contact"):
        if key in grasp.info:
            out[key] = grasp.info[key]
    out.update(extra)
    return out
