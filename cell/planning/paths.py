"""Collision-free paths: joint-space (direct line, else OMPL RRT-Connect, then shortcut) and
straight Cartesian lines of the TCP by interpolated IK, each step collision-checked."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from cell.planning.kinematics import Kinematics
from cell.planning.scene import PlanningScene
from robots.types import FloatArray


class PathError(RuntimeError):
    """No path. ``reason`` is one of: in_collision, planning_timeout, no_ik, ik_discontinuity."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class PathOptions:
    edge_resolution: float = 0.02  # rad, max joint step between checked states
    timeout: float = 1.0  # s wall, per OMPL query
    shortcut_attempts: int = 30
    seed: int = 0
    planner: str = "rrtconnect"


def edge_free(scene: PlanningScene, qa: FloatArray, qb: FloatArray, resolution: float) -> bool:
    """The straight joint-space segment is free at every ``resolution`` step (ends included).
    Checked coarse-to-fine (bisection order) so a blocked edge fails early."""
    n = max(int(np.ceil(np.max(np.abs(qb - qa)) / resolution)), 1)
    order = _bisection_order(n)
    return all(scene.is_valid(qa + (qb - qa) * (k / n)) for k in order)


def _bisection_order(n: int) -> list[int]:
    out = [n, 0]
    seen = {0, n}
    step = n
    while step > 1:
        step = max(step // 2, 1)
        for k in range(step, n, step):
            if k not in seen:
                seen.add(k)
                out.append(k)
    return out


def plan_joint_path(
    scene: PlanningScene, q_start: FloatArray, q_goal: FloatArray, opts: PathOptions
) -> list[FloatArray]:
    """Vertices of a collision-free piecewise-linear joint path from q_start to q_goal."""
    q_start, q_goal = np.asarray(q_start, float), np.asarray(q_goal, float)
    for name, q in (("start", q_start), ("goal", q_goal)):
        if not scene.kin.within_limits(q):
            raise PathError("limit_violation", f"{name} configuration outside the joint limits")
        hits = scene.collisions(q, first_only=True)
        if hits:
            raise PathError("in_collision", f"{name} configuration in collision: {hits[0][0]} vs {hits[0][1]}")
    if edge_free(scene, q_start, q_goal, opts.edge_resolution):
        return [q_start, q_goal]
    path = _ompl_plan(scene, q_start, q_goal, opts)
    return shortcut(scene, path, opts)


def _ompl_plan(scene: PlanningScene, q_start: FloatArray, q_goal: FloatArray, opts: PathOptions) -> list[FloatArray]:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    # OMPL's global seed, set before every query: the same query gives the same path whatever
    # ran before it in the process (OMPL logs an error when re-seeding; silenced here, and
    # measured to hold: tests/test_planning.py::test_path_around_box_obstacle)
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(opts.seed) + 1)  # OMPL refuses seed 0
    ou.setLogLevel(ou.LOG_WARN)
    kin = scene.kin
    # plan inside the limits, within a half turn around the two ends (keeps the search space small
    # and stops the wrist wandering through whole turns)
    lo = np.maximum(kin.lower, np.minimum(q_start, q_goal) - np.pi)
    hi = np.minimum(kin.upper, np.maximum(q_start, q_goal) + np.pi)
    space = ob.RealVectorStateSpace(6)
    bounds = ob.RealVectorBounds(6)
    for i in range(6):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)

    def valid(state) -> bool:  # type: ignore[no-untyped-def]
        return bool(scene.is_valid(np.array([state[i] for i in range(6)])))

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    # OMPL's resolution is a fraction of the space's extent (L2); make its steps <= edge_resolution
    si.setStateValidityCheckingResolution(opts.edge_resolution / space.getMaximumExtent())
    start, goal = space.allocState(), space.allocState()
    for i in range(6):
        start[i] = float(q_start[i])
        goal[i] = float(q_goal[i])
    ss.setStartAndGoalStates(start, goal)
    planner = {"rrtconnect": og.RRTConnect, "rrt": og.RRT}.get(opts.planner, og.RRTConnect)(si)
    ss.setPlanner(planner)
    t0 = time.perf_counter()
    status = ss.solve(float(opts.timeout))
    if not ss.haveExactSolutionPath():
        raise PathError(
            "planning_timeout", f"{opts.planner} found no path in {time.perf_counter() - t0:.2f} s ({status})"
        )
    p = ss.getSolutionPath()
    return [np.array([p.getState(k)[i] for i in range(6)]) for k in range(p.getStateCount())]


def shortcut(scene: PlanningScene, path: list[FloatArray], opts: PathOptions) -> list[FloatArray]:
    """Greedy shortcutting: from each vertex jump to the farthest one reachable in a free line,
    then a few seeded random shortcuts between points on the path."""
    pts = [np.asarray(p, float) for p in path]
    out = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        j = len(pts) - 1
        while j > i + 1 and not edge_free(scene, pts[i], pts[j], opts.edge_resolution):
            j -= 1
        out.append(pts[j])
        i = j
    rng = np.random.default_rng(opts.seed)
    for _ in range(opts.shortcut_attempts if len(out) > 2 else 0):
        if len(out) <= 2:
            break
        a, b = sorted(rng.choice(len(out) - 1, size=2, replace=False))
        if b - a < 1:
            continue
        ta, tb = rng.uniform(), rng.uniform()
        pa = out[a] + ta * (out[a + 1] - out[a])
        pb = out[b] + tb * (out[b + 1] - out[b])
        if edge_free(scene, pa, pb, opts.edge_resolution):
            out = [*out[: a + 1], pa, pb, *out[b + 1 :]]
    return _drop_collinear(out)


def _drop_collinear(path: list[FloatArray]) -> list[FloatArray]:
    out = [path[0]]
    for k in range(1, len(path) - 1):
        d1 = path[k] - out[-1]
        d2 = path[k + 1] - path[k]
        n1, n2 = np.linalg.norm(d1), np.linalg.norm(d2)
        if n1 < 1e-9 or (n2 > 1e-9 and abs(d1 @ d2 / (n1 * n2) - 1.0) < 1e-9):
            continue
        out.append(path[k])
    out.append(path[-1])
    return out


def cartesian_line(
    kin: Kinematics,
    scene: PlanningScene | None,
    q_start: FloatArray,
    T_world_goal: FloatArray,
    *,
    step: float = 0.005,
    max_joint_jump: float = 0.3,
    check_from: float = 0.0,
) -> list[FloatArray]:
    """Joint waypoints moving the TCP on a straight line (constant orientation slerp) from
    FK(q_start) to ``T_world_goal``; IK at each step seeded by the previous one, every step
    collision-checked (from fraction ``check_from`` of the line on, so a start resting in a
    permitted contact can leave it)."""
    from scipy.spatial.transform import Rotation, Slerp

    q = np.asarray(q_start, float)
    T0 = kin.fk(q)
    p0, p1 = T0[:3, 3], np.asarray(T_world_goal)[:3, 3]
    n = max(int(np.ceil(np.linalg.norm(p1 - p0) / step)), 1)
    R0, R1 = T0[:3, :3], np.asarray(T_world_goal)[:3, :3]
    if np.allclose(R0, R1, atol=1e-9):
        rots = np.repeat(R0[None], n, axis=0)
    else:  # all the interpolated rotations in one call (Slerp per step is slow)
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([R0, R1])))
        rots = slerp(np.arange(1, n + 1) / n).as_matrix()
    out = [q]
    for k in range(1, n + 1):
        s = k / n
        T = np.eye(4)
        T[:3, :3] = rots[k - 1]
        T[:3, 3] = p0 + s * (p1 - p0)
        sol = kin.ik(T, out[-1], max_solutions=1, numeric=False) or kin.ik(T, out[-1], max_solutions=1)
        if not sol:
            raise PathError("no_ik", f"no IK at {100 * s:.0f}% of the straight line ({kin.reachable_hint(T)})")
        qk = sol[0]
        jump = float(np.max(np.abs(qk - out[-1])))
        if jump > max_joint_jump:
            raise PathError("ik_discontinuity", f"joint jump of {jump:.2f} rad at {100 * s:.0f}% of the line")
        if scene is not None and s >= check_from:
            hits = scene.collisions(qk, first_only=True)
            if hits:
                raise PathError(
                    "in_collision", f"straight line blocked at {100 * s:.0f}%: {hits[0][0]} vs {hits[0][1]}"
                )
        out.append(qk)
    return out
