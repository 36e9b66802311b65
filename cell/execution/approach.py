"""The guarded approach: the arm stops at the first contact it feels instead of pushing on (and
faulting). Where it stopped, the jaws either straddle the target — the perceived points of the
target lie between the pads there — and the grasp closes there, or they do not, and the arm backs
off along the way it came (the approach, reversed: the path the planner checked) and the candidate
counts as failed."""

from __future__ import annotations

import numpy as np

from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry
from cell.planning.timing import Limits, time_path
from robots.hal import Arm
from robots.types import ContactEvent, ExecutionResult, FloatArray, JointTrajectory


def points_between_jaws(
    points: FloatArray, T_world_tcp: FloatArray, width: float, hand: HandGeometry = ROBOTIQ_2F85
) -> int:
    """How many of ``points`` (world) lie in the closing area of a hand whose TCP is at
    ``T_world_tcp``, open to ``width``: between the pads along the closing axis, within the pads'
    length along the approach and their width across."""
    if len(points) == 0:
        return 0
    local = (np.asarray(points, float) - T_world_tcp[:3, 3]) @ T_world_tcp[:3, :3]
    x0, x1 = -hand.tcp_offset, hand.finger_length - hand.tcp_offset  # hand bottom .. fingertips
    inside = (
        (local[:, 0] >= x0)
        & (local[:, 0] <= x1)
        & (np.abs(local[:, 1]) <= min(width, hand.max_width) / 2)
        & (np.abs(local[:, 2]) <= hand.finger_width / 2)
    )
    return int(np.count_nonzero(inside))


def back_off(arm: Arm, approach: JointTrajectory, contact: ContactEvent, speed_scale: float) -> ExecutionResult:
    """Retrace the approach from where the arm stopped back to its start (the pre-grasp pose), at
    ``speed_scale`` of the arm's limits. The waypoints are the planned approach's own samples."""
    q_now = np.asarray(arm.joint_positions(), float)
    k = int(np.clip(contact.sample, 0, len(approach) - 1))
    path = np.vstack([q_now, approach.positions[k::-1]])
    step = max(1, len(path) // 25)  # a smooth spline through ~25 of the samples
    path = np.vstack([path[::step], path[-1:]])
    specs = arm.specs
    rate = 1.0 / float(approach.times[1] - approach.times[0])
    lim = Limits.of(specs, speed_scale, rate)
    return arm.execute(time_path(path, lim, smooth=True, joint_names=approach.joint_names))
