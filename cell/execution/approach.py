"""The guarded approach: the arm stops at the first contact it feels instead of pushing on (and
faulting). Where it stopped, the jaws either straddle the target — the perceived points of the
target lie between the pads there — and the grasp closes there, or they do not, and the arm backs
off along the way it came (the approach, reversed: the path the planner checked) and the candidate
counts as failed."""

from __future__ import annotations

import numpy as np

from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry
from cell.planning.timing import Limits, TimingError, time_path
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


MIN_SPACING = 1e-3  # rad between the back-off's waypoints: a spline through near-repeats has no timing


def retrace_path(q_now: FloatArray, approach: FloatArray, sample: int, points: int = 25) -> FloatArray:
    """Waypoints from ``q_now`` back along the approach's samples ``sample .. 0`` to its start, about
    ``points`` of them, none closer than ``MIN_SPACING`` to the one before (just ``q_now`` when that close to
    the start already). A stop a hair past a sample, or at the approach's very start, otherwise
    gives a spline TOPP-RA cannot time (a fault in sim, found on a procedural pile: a contact 4 mm
    into the approach)."""
    k = int(np.clip(sample, 0, len(approach) - 1))
    back = np.asarray(approach, float)[k::-1]
    step = max(1, len(back) // points)
    pts = [np.asarray(q_now, float)]
    for q in back[:-1:step]:
        if np.linalg.norm(q - pts[-1]) >= MIN_SPACING:
            pts.append(q)
    if np.linalg.norm(back[-1] - pts[-1]) >= MIN_SPACING:
        pts.append(back[-1])
    elif len(pts) > 1:
        pts[-1] = back[-1]  # end exactly at the approach's start
    # else: stopped within MIN_SPACING of the start, already there (no motion)
    return np.vstack(pts)


def back_off(arm: Arm, approach: JointTrajectory, contact: ContactEvent, speed_scale: float) -> ExecutionResult:
    """Retrace the approach from where the arm stopped back to its start (the pre-grasp pose), at
    ``speed_scale`` of the arm's limits. The waypoints are the planned approach's own samples: one
    spline through them, or where that cannot be timed, straight between them (stopping at each)."""
    path = retrace_path(np.asarray(arm.joint_positions(), float), approach.positions, contact.sample)
    rate = 1.0 / float(approach.times[1] - approach.times[0])
    lim = Limits.of(arm.specs, speed_scale, rate)
    try:
        traj = time_path(path, lim, smooth=True, joint_names=approach.joint_names)
    except TimingError:
        traj = time_path(path, lim, smooth=False, joint_names=approach.joint_names)
    return arm.execute(traj)
