"""The staged grasp motion: a scored grasp -> IK, collision-free paths, TOPP-RA trajectories.

Stages (each arm stage a JointTrajectory that starts where the previous one ends):

    open      gripper  open fully (the planning scene models open fingers)
    pre_grasp arm      current -> pre-grasp (``approach_offset`` behind the grasp), joint space
    approach  arm      straight TCP line to the grasp; the fingers may touch the target voxels
                       in the last ``finger_contact_distance`` (``scene.allow_finger_contact``)
    close     gripper  close; then ``scene.attach_object`` (the target's voxels move with the TCP)
    lift      arm      straight up by ``lift_height``, object attached
    transit   arm      joint space to the drop pose above the bin, object attached
    release   gripper  open; then ``scene.detach_object``
    home      arm      joint space back to the home configuration

Frames: a Grasp's T_world_grasp is the paper's hand frame (x approach, y closing, origin at the
hand bottom). The composed URDF's ``tcp`` link has the same axes with its origin between the pads,
so T_world_tcp = T_world_grasp @ translate(hand.tcp_offset, 0, 0). A grasp turned half a turn
about its approach axis is the same grasp; both are tried and the IK nearest the arm wins.

Running a plan on the arm and gripper is ``cell.execution.run_plan``'s.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry
from cell.planning.components import point_components
from cell.planning.kinematics import Kinematics
from cell.planning.paths import PathError, PathOptions, cartesian_line, plan_joint_path
from cell.planning.scene import Box, PlanningScene, box_from_points
from cell.planning.timing import Limits, TimingError, check_limits, time_path
from cell.types import Grasp
from robots.types import FloatArray, JointTrajectory

REASONS = ("no_ik", "in_collision", "planning_timeout", "limit_violation", "ik_discontinuity")
ATTACH_MARGIN = 0.005  # m around the held points' box
STAGES = ("open", "pre_grasp", "approach", "close", "lift", "transit", "release", "home")


@dataclass
class Stage:
    name: str
    kind: Literal["arm", "gripper"]
    trajectory: JointTrajectory | None = None
    gripper_command: Literal["open", "close"] | None = None
    gripper_width: float | None = None  # target opening for "open" (None: fully open)


@dataclass
class GraspPlan:
    grasp: Grasp
    stages: list[Stage]
    q_grasp: FloatArray
    T_world_tcp: FloatArray
    object_box: Box | None
    timings: dict[str, float] = field(default_factory=dict)
    grasp_shift: float = 0.0  # m the grasp was backed off along its approach (table clearance)
    target_points: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))  # observed, world: the target
    opening: float | None = None  # m the jaws open to for the approach (None: fully open)
    drop: dict[str, object] | None = None  # where the TCP lets go: offset from the bin's centre, overhang (m)

    def stage(self, name: str) -> Stage:
        for s in self.stages:
            if s.name == name:
                return s
        raise KeyError(name)

    @property
    def arm_duration(self) -> float:
        return sum(s.trajectory.duration for s in self.stages if s.trajectory is not None)


@dataclass
class Rejection:
    grasp: Grasp
    reason: str  # one of REASONS
    stage: str
    detail: str
    timings: dict[str, float] = field(default_factory=dict)

    def __str__(self) -> str:
        return f"{self.reason} ({self.stage}): {self.detail}"


@dataclass(frozen=True)
class ArmLimits:
    """What the planner plans against: position, velocity and acceleration limits, control rate."""

    joint_names: tuple[str, ...]
    lower_limits: FloatArray
    upper_limits: FloatArray
    velocity_limits: FloatArray
    acceleration_limits: FloatArray
    control_rate_hz: float

    @property
    def dof(self) -> int:
        return len(self.joint_names)


def arm_limits_from_config(kin: Kinematics, cfg: object) -> ArmLimits:
    """UR5 velocity limits (URDF) times ``robot.velocity_scale``; acceleration limits from
    ``robot.acceleration_limits`` (chosen: the URDF has none); rate from ``planning``."""
    r = cfg.robot  # type: ignore[attr-defined]
    return ArmLimits(
        kin.joint_names,
        kin.lower.copy(),
        kin.upper.copy(),
        kin.velocity_limits * float(r.velocity_scale),
        np.asarray(r.acceleration_limits, float),
        float(cfg.planning.control_rate_hz),  # type: ignore[attr-defined]
    )


def arm_limits_from_specs(specs: object) -> ArmLimits:
    """Plan against an arm's own specs (``robots.hal.ArmSpecs``: limits and control rate), e.g. a
    real UR whose controller takes samples at another rate than the simulator."""
    return ArmLimits(
        tuple(specs.joint_names),  # type: ignore[attr-defined]
        np.asarray(specs.lower_limits, float),  # type: ignore[attr-defined]
        np.asarray(specs.upper_limits, float),  # type: ignore[attr-defined]
        np.asarray(specs.velocity_limits, float),  # type: ignore[attr-defined]
        np.asarray(specs.acceleration_limits, float),  # type: ignore[attr-defined]
        float(specs.control_rate_hz),  # type: ignore[attr-defined]
    )


def grasp_tcp_pose(grasp: Grasp, hand: HandGeometry = ROBOTIQ_2F85) -> FloatArray:
    """T_world_tcp for a grasp in the paper's hand frame (shift by tcp_offset along approach)."""
    T = np.eye(4)
    T[0, 3] = hand.tcp_offset
    return np.asarray(grasp.T_world_grasp, float) @ T


def _flip_about_x(T: FloatArray) -> FloatArray:
    F = np.diag([1.0, -1.0, -1.0, 1.0])
    return T @ F


def contact_region(grasp: Grasp, hand: HandGeometry, contact_distance: float) -> Box:
    """Where the gripper sweeps in the last ``contact_distance`` of the approach (grasp frame:
    from the palm's start position to the fingertips, the full opening wide, the body high)."""
    x0, x1 = -contact_distance - 0.005, hand.finger_length + 0.005
    half_y = hand.max_width / 2 + hand.finger_thickness + 0.005
    half_z = hand.palm_height / 2
    T = np.asarray(grasp.T_world_grasp, float).copy()
    T[:3, 3] = T[:3, :3] @ np.array([(x0 + x1) / 2, 0.0, 0.0]) + T[:3, 3]
    return Box(T, (x1 - x0, 2 * half_y, 2 * half_z))


def preshape_opening(scene: PlanningScene, grasp: Grasp, hand: HandGeometry, clearance: float) -> float | None:
    """How wide the jaws open for the approach (m): each pad ``clearance`` beyond the observed point
    farthest from the grasp's centre plane along the closing axis, among those where the pads will
    sweep as they close (hand bottom to ``closing_rise`` past the tips, the pads' width and a voxel
    across); at most the full opening. None (fully open, as the paper's hand) when ``clearance`` is 0
    or nothing was observed there. Opened fully, the 2F-85's fingers stand 43 mm out on each side:
    taking a cup's wall, the inner one reaches the far wall; in a pile, a neighbour."""
    pts = scene.observed_points
    if not clearance > 0 or len(pts) == 0:
        return None
    T = np.asarray(grasp.T_world_grasp, float)
    local = (pts - T[:3, 3]) @ T[:3, :3]
    x, y, z = local[:, 0], np.abs(local[:, 1]), np.abs(local[:, 2])
    m = (x >= 0.0) & (x <= hand.finger_length + hand.closing_rise)
    m &= (y <= hand.max_width / 2) & (z <= hand.finger_width / 2 + scene.resolution)
    if not m.any():
        return None
    opening = 2.0 * (float(y[m].max()) + float(clearance))
    return None if opening >= hand.max_width else round(max(opening, hand.min_width), 5)


def target_points(scene: PlanningScene, grasp: Grasp, hand: HandGeometry, cfg: object) -> FloatArray:
    """Observed points that belong to the grasped object: between the jaws (the grasp width plus
    a voxel), from the hand bottom to ``attach_depth`` past the fingertips."""
    p = cfg  # PlanningConfig
    pts = scene.observed_points
    if len(pts) == 0:
        return pts
    T = np.asarray(grasp.T_world_grasp, float)
    local = (pts - T[:3, 3]) @ T[:3, :3]
    half_y = min(grasp.width, hand.max_width) / 2 + scene.resolution
    m = (
        (local[:, 0] >= 0.0)
        & (local[:, 0] <= hand.finger_length + p.attach_depth)  # type: ignore[attr-defined]
        & (np.abs(local[:, 1]) <= half_y)
        & (np.abs(local[:, 2]) <= p.attach_half_height)  # type: ignore[attr-defined]
    )
    return pts[m]


class _Fail(Exception):
    def __init__(self, reason: str, stage: str, detail: str) -> None:
        super().__init__(detail)
        self.reason, self.stage, self.detail = reason, stage, detail


def _time(
    stage: str, path: list[FloatArray], lim: ArmLimits, smooth: bool, pcfg: object, scale: float = 1.0
) -> JointTrajectory:
    limits = Limits(lim.velocity_limits * scale, lim.acceleration_limits * scale, lim.control_rate_hz)
    try:
        traj = time_path(
            np.stack(path),
            limits,
            smooth=smooth,
            gridpoints=pcfg.gridpoints_per_segment,
            joint_names=lim.joint_names,  # type: ignore[attr-defined]
        )
        check_limits(traj, lim, current=path[0])
    except TimingError as exc:
        raise _Fail("limit_violation", stage, str(exc)) from exc
    return traj


def _path(stage: str, fn, *args, **kw) -> list[FloatArray]:  # type: ignore[no-untyped-def]
    try:
        return fn(*args, **kw)
    except PathError as exc:
        reason = exc.reason if exc.reason in REASONS else "in_collision"
        raise _Fail(reason, stage, exc.detail) from exc


def drop_height(cfg: object, reach: float | None) -> float:
    """How high above the bin's rim the TCP lets go (m): ``drop_clearance`` over the farthest
    observed point of the held object from the TCP (``object_reach``: it clears the rim however it
    hangs), at least ``min_drop_height``, at most ``drop_height`` (also where the reach is unknown).
    A low release keeps what is dropped in a 10 cm deep bin: from 25 cm cups bounced out."""
    p = cfg.planning  # type: ignore[attr-defined]
    if reach is None or not np.isfinite(reach):
        return float(p.drop_height)
    return float(min(p.drop_height, max(p.min_drop_height, reach + p.drop_clearance)))


def drop_pose_candidates(cfg: object, n_yaw: int = 8, height: float | None = None) -> list[FloatArray]:
    """TCP poses above the bin pointing down (approach = -z), at several yaws, ``height`` above its
    rim (``planning.drop_height`` when None)."""
    p, w = cfg.planning, cfg.world  # type: ignore[attr-defined]
    cx, cy, cz = w.bin_center
    z = cz + w.bin_size[2] + (p.drop_height if height is None else height)
    out = []
    for k in range(n_yaw):
        a = 2 * np.pi * k / n_yaw
        y_axis = np.array([np.cos(a), np.sin(a), 0.0])
        x_axis = np.array([0.0, 0.0, -1.0])
        T = np.eye(4)
        T[:3, :3] = np.stack([x_axis, y_axis, np.cross(x_axis, y_axis)], axis=1)
        T[:3, 3] = [cx, cy, z]
        out.append(T)
    return out


def centred_drops(cfg: object, drops: list[FloatArray], held_tcp: FloatArray) -> list[tuple[FloatArray, float]]:
    """Each drop pose moved in x and y (at most ``drop_max_offset`` from the bin's centre in x and in y) so that
    the held object's footprint (``held_tcp``: its observed points in the TCP frame, as grasped) is
    centred over the bin, with how far that footprint still reaches past the inside of the bin's
    walls (m, 0 where it fits). A long object held at one end hung over the rim from a TCP at
    the bin's centre: a hammer, a chain, a plate (the default bin is 22 cm, they are 26-33 cm)."""
    p = cfg.planning  # type: ignore[attr-defined]
    centre = np.asarray(cfg.world.bin_center, float)[:2]  # type: ignore[attr-defined]
    out = []
    for T in drops:
        xy = (held_tcp @ T[:3, :3].T)[:, :2]  # the footprint's offsets from the TCP at this yaw
        shift = np.clip(-(xy.min(axis=0) + xy.max(axis=0)) / 2, -p.drop_max_offset, p.drop_max_offset)
        T = T.copy()
        T[:2, 3] = centre + shift
        out.append((T, footprint_overhang(cfg, T, held_tcp)))
    return out


def footprint_overhang(cfg: object, T_drop: FloatArray, held_tcp: FloatArray) -> float:
    """How far the held object's footprint (``held_tcp``, TCP frame) reaches past the inside of the
    bin's walls with the TCP at ``T_drop`` (m, 0 where it fits)."""
    w = cfg.world  # type: ignore[attr-defined]
    inner = np.asarray(w.bin_size, float)[:2] / 2 - float(w.bin_wall)
    xy = (held_tcp @ T_drop[:3, :3].T)[:, :2] + T_drop[:2, 3] - np.asarray(w.bin_center, float)[:2]
    return float(max(0.0, np.max(np.maximum(xy.max(axis=0) - inner, -inner - xy.min(axis=0)))))


def _check_inputs(grasp: Grasp, q_current: FloatArray) -> None:
    """Refuse malformed input with a message naming the field (not a deep numpy traceback)."""
    T = np.asarray(grasp.T_world_grasp, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"grasp.T_world_grasp must be a finite 4x4 transform, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise ValueError("grasp.T_world_grasp rotation is not orthonormal and right-handed")
    if not (np.isfinite(grasp.width) and grasp.width >= 0):
        raise ValueError(f"grasp.width must be a finite opening >= 0, got {grasp.width}")
    q = np.asarray(q_current, dtype=float)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise ValueError(f"q_current must be 6 finite joint positions, got {q.tolist()}")


def plan_grasp(
    grasp: Grasp,
    q_current: FloatArray,
    scene: PlanningScene,
    cfg: object,
    *,
    hand: HandGeometry = ROBOTIQ_2F85,
    limits: ArmLimits | None = None,
) -> GraspPlan | Rejection:
    """Plan every stage of one grasp, or say why not. The scene is left as it was found."""
    kin = scene.kin
    _check_inputs(grasp, q_current)
    pcfg = cfg.planning  # type: ignore[attr-defined]
    lim = limits or arm_limits_from_config(kin, cfg)
    home = np.asarray(cfg.robot.home, float)  # type: ignore[attr-defined]
    q_current = np.asarray(q_current, float)
    opts = PathOptions(
        edge_resolution=pcfg.edge_resolution,
        timeout=pcfg.planner_timeout,
        seed=pcfg.planner_seed,
        planner=pcfg.planner,
    )
    timings: dict[str, float] = {}
    state = scene.snapshot()
    t_all = time.perf_counter()
    try:
        return _plan(grasp, q_current, home, scene, kin, pcfg, cfg, hand, lim, opts, timings)
    except _Fail as f:
        timings["total"] = time.perf_counter() - t_all
        return Rejection(grasp, f.reason, f.stage, f.detail, timings)
    finally:
        scene.restore(state)
        timings.setdefault("total", time.perf_counter() - t_all)


def table_clear_grasp(grasp: Grasp, hand: HandGeometry, pcfg: object, table_top_z: float) -> tuple[Grasp, float]:
    """The grasp backed off along its approach so that the fingertips, which the 2F-85's linkage
    carries ``closing_rise`` further along the approach as it closes, stay ``tip_clearance`` above
    the table; (grasp, shift in m). Raises _Fail when more than ``max_table_shift`` is needed."""
    T = np.asarray(grasp.T_world_grasp, float)
    x = hand.finger_length + hand.closing_rise
    corners = np.array([[x, sy * hand.max_width / 2, sz * hand.finger_width / 2] for sy in (-1, 1) for sz in (-1, 1)])
    z_low = float(np.min(corners @ T[:3, :3].T[:, 2] + T[2, 3]))
    deficit = table_top_z + pcfg.tip_clearance - z_low  # type: ignore[attr-defined]
    if deficit <= 0:
        return grasp, 0.0
    down = -float(T[2, 0])  # how much backing off along -approach raises the hand
    shift = deficit / down if down > 0.1 else np.inf
    if shift > pcfg.max_table_shift:  # type: ignore[attr-defined]
        raise _Fail("in_collision", "close", f"the closed fingertips would be {deficit * 1000:.1f} mm into the table")
    T2 = T.copy()
    T2[:3, 3] -= T[:3, 0] * shift
    return Grasp(T2, grasp.width, grasp.score, grasp.points_in_hand, dict(grasp.info)), float(shift)


def _plan(grasp, q_current, home, scene, kin, pcfg, cfg, hand, lim, opts, timings) -> GraspPlan:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    original = grasp
    grasp, shift = table_clear_grasp(grasp, hand, pcfg, float(cfg.world.table_top_z))
    T_tcp = grasp_tcp_pose(grasp, hand)
    approach = T_tcp[:3, 0]
    # IK of the grasp pose (both jaw orders), nearest to the current configuration first
    cands: list[tuple[float, FloatArray, FloatArray]] = []
    for T in (T_tcp, _flip_about_x(T_tcp)):
        for q in kin.ik(T, q_current):
            cands.append((float(np.linalg.norm(q - q_current)), q, T))
    cands.sort(key=lambda c: c[0])
    timings["ik"] = time.perf_counter() - t0
    if not cands:
        raise _Fail("no_ik", "approach", f"grasp pose has no IK within the joint limits ({kin.reachable_hint(T_tcp)})")

    region = contact_region(grasp, hand, pcfg.finger_contact_distance)
    # how high the lift goes, from the scene as perceived (a failed candidate below leaves it
    # without the target's voxels); every candidate puts the TCP at the same place
    target = target_points(scene, grasp, hand, pcfg)
    held = held_points(scene, target)
    reach = float(np.max(np.linalg.norm(held - cands[0][2][:3, 3], axis=1))) if len(held) else None
    high = _hang_lift(reach, cands[0][2], cfg)
    drop = drop_height(cfg, reach)
    last: _Fail | None = None
    state = scene.snapshot()  # each IK candidate plans in the scene as perceived
    for _, q_grasp, T_goal in cands[: pcfg.ik_candidates]:
        try:
            plan = _plan_from(
                grasp,
                q_grasp,
                T_goal,
                approach,
                region,
                q_current,
                home,
                scene,
                kin,
                pcfg,
                cfg,
                hand,
                lim,
                opts,
                timings,
                high,
                drop,
                held,
            )
            plan.grasp, plan.grasp_shift = original, shift
            return plan
        except _Fail as f:
            last = f
            # attaching took the target's points out of the observed scene: put them back, or
            # the next candidate would plan as if the target (and what its box held) were gone
            scene.restore(state)
    assert last is not None
    raise last


def _plan_from(
    grasp, q_grasp, T_goal, approach, region, q_current, home, scene, kin, pcfg, cfg, hand, lim, opts, timings, high,
    drop, held,
) -> GraspPlan:  # type: ignore[no-untyped-def]
    opening = preshape_opening(scene, grasp, hand, pcfg.preshape_clearance)  # before attaching takes the target out
    t = time.perf_counter()
    approach_path = _approach_path(q_grasp, T_goal, approach, region, scene, kin, pcfg)
    q_pre = approach_path[0]
    timings["approach_path"] = time.perf_counter() - t
    t = time.perf_counter()
    pre_path = _path("pre_grasp", plan_joint_path, scene, q_current, q_pre, opts)
    timings["pre_grasp_path"] = time.perf_counter() - t
    t = time.perf_counter()
    target = target_points(scene, grasp, hand, pcfg)
    obj_box = _attach_target(scene, grasp, T_goal, hand, pcfg, target)  # the target's voxels move with the hand
    timings["attach"] = time.perf_counter() - t
    t = time.perf_counter()
    lift_pieces = _lift_path(scene, kin, q_grasp, T_goal, high, pcfg, target)
    lift_path = lift_pieces[-1]
    timings["lift_path"] = time.perf_counter() - t
    t = time.perf_counter()
    transit_path, q_drop, where = _transit_path(lift_path[-1], scene, kin, cfg, opts, drop, in_tcp_frame(held, T_goal))
    timings["transit_path"] = time.perf_counter() - t
    scene.detach_object()
    t = time.perf_counter()
    home_path = _path("home", plan_joint_path, scene, q_drop, home, opts)
    timings["home_path"] = time.perf_counter() - t
    t = time.perf_counter()
    stages = _timed_stages(pre_path, approach_path, lift_pieces, transit_path, home_path, lim, pcfg, opening)
    timings["timing"] = time.perf_counter() - t
    return GraspPlan(
        grasp, stages, q_grasp, T_goal, obj_box, timings, target_points=target, opening=opening, drop=where
    )


def _approach_path(q_grasp, T_goal, approach, region, scene, kin, pcfg) -> list[FloatArray]:  # type: ignore[no-untyped-def]
    """The straight approach, planned backwards from the grasp so that the line ends exactly on
    it; the fingers may touch the target's voxels in its last ``finger_contact_distance``."""
    T_pre = T_goal.copy()
    T_pre[:3, 3] -= approach * pcfg.approach_offset
    back = _path(
        "approach",
        cartesian_line,
        kin,
        None,
        q_grasp,
        T_pre,
        step=pcfg.cartesian_step,
        max_joint_jump=pcfg.cartesian_max_joint_jump,
    )
    n_contact = int(np.floor(pcfg.finger_contact_distance / pcfg.cartesian_step + 1e-9))
    scene.allow_finger_contact(region)
    for k, q in enumerate(back):
        if k == n_contact + 1:
            scene.clear_finger_contact()
        hits = scene.collisions(q, first_only=True)
        if hits:
            d = k * pcfg.cartesian_step
            raise _Fail(
                "in_collision", "approach", f"{hits[0][0]} vs {hits[0][1]} at {d * 100:.1f} cm before the grasp"
            )
    scene.clear_finger_contact()
    return back[::-1]


def _attach_target(
    scene: PlanningScene, grasp: Grasp, T_goal: FloatArray, hand: HandGeometry, pcfg: object, pts: FloatArray
) -> Box:
    """Close + attach: the observed points between the jaws become an object box that moves with
    the hand (an object as wide as the grasp when nothing was observed there)."""
    if len(pts):
        obj_box = box_from_points(pts, T_goal, margin=ATTACH_MARGIN)
    else:
        half_height = pcfg.attach_half_height  # type: ignore[attr-defined]
        obj_box = Box(T_goal.copy(), (hand.finger_length, max(grasp.width, 0.01), 2 * half_height))
    scene.attach_object(T_goal, box=obj_box)
    return obj_box


def _transit_path(
    q_lift: FloatArray,
    scene: PlanningScene,
    kin: Kinematics,
    cfg: object,
    opts: PathOptions,
    height: float,
    held_tcp: FloatArray | None = None,
) -> tuple[list[FloatArray], FloatArray, dict[str, object]]:
    """(path, drop configuration, where it lets go) to the drop pose ``height`` above the bin's
    rim: the nearest IK over several yaws that is free with the object. With the held object's
    observed points in the TCP frame (``held_tcp``) and ``drop_centre = object``, the poses centre
    it over the bin and are tried first, the yaws whose footprint fits inside the walls (to within
    5 mm: the overhang rounded to 1 cm steps) before the others, then the nearest IK; the poses over
    the bin's centre follow, in case none of the moved ones is reachable and free. With ``tcp`` (or
    nothing known of the object), the poses over the centre, nearest IK first. Where: the TCP's
    offset from the bin's centre and the footprint's overhang there (m; None without observed
    points of the object)."""
    known = held_tcp is not None and len(held_tcp) > 0
    plain = drop_pose_candidates(cfg, height=height)
    over_plain = [footprint_overhang(cfg, T, held_tcp) if known else None for T in plain]  # type: ignore[arg-type]
    poses: list[tuple[int, int, FloatArray, float | None]] = [
        (1, 0, T, o) for T, o in zip(plain, over_plain, strict=True)
    ]
    if known and cfg.planning.drop_centre == "object":  # type: ignore[attr-defined]
        centred = centred_drops(cfg, plain, held_tcp)  # type: ignore[arg-type]
        poses = [(0, round(o / 0.01), T, o) for T, o in centred] + poses
    drops = []
    for group, bucket, T_drop, over in poses:
        for q in kin.ik(T_drop, q_lift, max_solutions=2):
            drops.append((group, bucket, float(np.linalg.norm(q - q_lift)), q, T_drop, over))
    drops.sort(key=lambda d: (d[0], d[1], d[2]))
    chosen = next((d for d in drops if scene.is_valid(d[3])), None)
    if chosen is None:
        raise _Fail("no_ik" if not drops else "in_collision", "transit", "no free IK for the drop pose above the bin")
    _, _, _, q_drop, T_drop, over = chosen
    offset = np.asarray(T_drop[:2, 3]) - np.asarray(cfg.world.bin_center, float)[:2]  # type: ignore[attr-defined]
    where = {"offset": [round(float(v), 4) for v in offset], "overhang": None if over is None else round(over, 4)}
    return _path("transit", plan_joint_path, scene, q_lift, q_drop, opts), q_drop, where


def hang_lift_height(scene: PlanningScene, target: FloatArray, T_tcp: FloatArray, cfg: object) -> float:
    """How high to lift so that the grasped object clears the table by ``hang_clearance`` even if it
    swings to hang from the grip (a plate held by its rim, a bottle by its cap): the observed
    points connected to the target (voxel neighbours, grown from the points between the jaws) give
    its farthest point from the TCP. At least ``lift_height``, at most ``max_lift_height``."""
    return _hang_lift(object_reach(scene, target, T_tcp), T_tcp, cfg)


def _hang_lift(reach: float | None, T_tcp: FloatArray, cfg: object) -> float:
    pcfg = cfg.planning  # type: ignore[attr-defined]
    base = float(pcfg.lift_height)
    if reach is None:
        return base
    tcp = np.asarray(T_tcp, float)[:3, 3]
    above_table = float(tcp[2]) - float(cfg.world.table_top_z)  # type: ignore[attr-defined]
    need = reach + float(pcfg.hang_clearance) - above_table
    return float(min(max(base, need), max(base, float(pcfg.max_lift_height))))


def held_points(scene: PlanningScene, target: FloatArray) -> FloatArray:
    """The observed points of the grasped object (world): those connected to the target's (voxel
    neighbours, grown from the points between the jaws). Empty when nothing is known of it."""
    pts = scene.observed_points
    if len(target) == 0 or len(pts) == 0:
        return np.zeros((0, 3))
    r = 1.5 * scene.resolution
    return pts[connected_to(pts, target, r, labels=scene.observed_components(r))]


def in_tcp_frame(points: FloatArray, T_tcp: FloatArray) -> FloatArray:
    T = np.asarray(T_tcp, float)
    return (np.asarray(points, float).reshape(-1, 3) - T[:3, 3]) @ T[:3, :3]


def object_reach(scene: PlanningScene, target: FloatArray, T_tcp: FloatArray) -> float | None:
    """The farthest observed point of the grasped object from the TCP (m, ``held_points``); None
    when nothing is known of it."""
    part = held_points(scene, target)
    if len(part) == 0:
        return None
    return float(np.max(np.linalg.norm(part - np.asarray(T_tcp, float)[:3, 3], axis=1)))


def connected_to(
    points: FloatArray,
    seeds: FloatArray,
    radius: float,
    seed_radius: float | None = None,
    labels: NDArray[np.int64] | None = None,
) -> NDArray[np.bool_]:
    """Which ``points`` are connected to ``seeds`` through neighbours closer than ``radius`` (the
    first step from the seeds may be ``seed_radius`` long: across the gap an attached box leaves):
    the whole ``radius`` components of the points within the first step. ``labels`` =
    ``point_components(points, radius)`` where the caller has them already (the scene caches its own)."""
    if len(points) == 0 or len(seeds) == 0:
        return np.zeros(len(points), dtype=bool)
    labels = point_components(points, radius) if labels is None else labels
    step = radius if seed_radius is None else max(radius, seed_radius)
    # each point's nearest seed, from a tree of the seeds: a ball query per seed over the points
    # returned every neighbour of every seed (hundreds each in a dense cloud) as Python lists
    near, _ = cKDTree(np.asarray(seeds, dtype=float).reshape(-1, 3)).query(
        points, k=1, distance_upper_bound=step * (1.0 + 1e-9)
    )
    hit = near <= step
    return np.isin(labels, np.unique(labels[hit])) if hit.any() else np.zeros(len(points), dtype=bool)


def _rest_of_target(scene: PlanningScene, target: FloatArray) -> NDArray[np.bool_]:
    """The observed points of the held object outside its attached box: connected to the target's
    points, across the gap that attaching left (the box's margin and a voxel)."""
    pts = scene.observed_points
    if len(target) == 0 or len(pts) == 0:
        return np.zeros(len(pts), dtype=bool)
    r = 1.5 * scene.resolution
    return connected_to(pts, target, r, seed_radius=ATTACH_MARGIN + scene.resolution + r)


def _lift_path(scene, kin, q_grasp, T_goal, high, pcfg, target) -> list[list[FloatArray]]:  # type: ignore[no-untyped-def]
    """Straight up from the grasp by ``lift_height``, then on up to ``high`` (``hang_lift_height``)
    where that is free and reachable: the pieces, each timed on its own (the first as the usual
    lift, from rest to rest). The held object leaves what it rests on: its box may touch the table,
    and the rest of it (observed points connected to the part held, outside the box) is no obstacle."""
    base = float(pcfg.lift_height)
    rest = _rest_of_target(scene, target)
    with scene.attached_may_touch("table"), scene.without_observed(rest):
        pieces = [_path("lift", _straight_up, scene, kin, q_grasp, T_goal, base, pcfg)]
        if high > base:
            T_up = np.array(T_goal, dtype=float)
            T_up[2, 3] += base
            with contextlib.suppress(PathError):  # not free or not reachable that high: the usual lift
                pieces.append(_straight_up(scene, kin, pieces[0][-1], T_up, high - base, pcfg))
    return pieces


def _straight_up(scene, kin, q_from, T_from, height, pcfg) -> list[FloatArray]:  # type: ignore[no-untyped-def]
    T_lift = np.array(T_from, dtype=float)
    T_lift[2, 3] += height
    jump = pcfg.cartesian_max_joint_jump
    return cartesian_line(kin, scene, q_from, T_lift, step=pcfg.cartesian_step, max_joint_jump=jump, check_from=1e-9)


def _timed_stages(pre_path, approach_path, lift_pieces, transit_path, home_path, lim, pcfg, opening) -> list[Stage]:  # type: ignore[no-untyped-def]
    """Every stage in order, each arm stage timed by TOPP-RA and checked against the limits (the
    lift's pieces each on its own, one after the other); the jaws open to ``opening`` before the
    approach (None: fully) and fully at the release."""
    lift = _chain([_time("lift", piece, lim, True, pcfg, pcfg.approach_speed_scale) for piece in lift_pieces])
    return [
        Stage("open", "gripper", gripper_command="open", gripper_width=opening),
        Stage("pre_grasp", "arm", _time("pre_grasp", pre_path, lim, False, pcfg)),
        Stage("approach", "arm", _time("approach", approach_path, lim, True, pcfg, pcfg.approach_speed_scale)),
        Stage("close", "gripper", gripper_command="close"),
        Stage("lift", "arm", lift),
        Stage("transit", "arm", _time("transit", transit_path, lim, False, pcfg, pcfg.carry_speed_scale)),
        Stage("release", "gripper", gripper_command="open"),
        Stage("home", "arm", _time("home", home_path, lim, False, pcfg)),
    ]


def _chain(parts: list[JointTrajectory]) -> JointTrajectory:
    """Trajectories that each end where (and at rest as) the next begins, as one."""
    out = parts[0]
    for b in parts[1:]:
        acc = None
        if out.accelerations is not None and b.accelerations is not None:
            acc = np.vstack([out.accelerations, b.accelerations[1:]])
        out = JointTrajectory(
            times=np.concatenate([out.times, out.times[-1] + b.times[1:]]),
            positions=np.vstack([out.positions, b.positions[1:]]),
            velocities=np.vstack([out.velocities, b.velocities[1:]]),
            accelerations=acc,
            joint_names=out.joint_names,
        )
    return out


def replan_from_contact(
    plan: GraspPlan, q_now: FloatArray, scene: PlanningScene, cfg: object, *, limits: ArmLimits | None = None
) -> GraspPlan | Rejection:
    """The rest of a grasp closed early, where its guarded approach stopped at ``q_now``: lift
    straight up from there, transit to the bin and home, with the target's box attached to the hand
    where it now is. The same plan otherwise (the stages before the close are what already ran)."""
    kin, pcfg = scene.kin, cfg.planning  # type: ignore[attr-defined]
    lim = limits or arm_limits_from_config(kin, cfg)
    opts = PathOptions(pcfg.edge_resolution, pcfg.planner_timeout, seed=pcfg.planner_seed, planner=pcfg.planner)
    home = np.asarray(cfg.robot.home, float)  # type: ignore[attr-defined]
    q_now = np.asarray(q_now, float)
    T_now = kin.fk(q_now)
    held = held_points(scene, plan.target_points)  # before attaching takes them out
    reach = float(np.max(np.linalg.norm(held - T_now[:3, 3], axis=1))) if len(held) else None
    drop = drop_height(cfg, reach)
    state = scene.snapshot()
    try:
        if plan.object_box is not None:
            scene.attach_object(T_now, box=plan.object_box)  # the object stays where it is; it moves with the hand
        T_lift = T_now.copy()
        T_lift[2, 3] += pcfg.lift_height
        rest = _rest_of_target(scene, plan.target_points)
        with scene.attached_may_touch("table"), scene.without_observed(rest):  # as in plan_grasp's lift
            lift = _path("lift", cartesian_line, kin, scene, q_now, T_lift, step=pcfg.cartesian_step,
                         max_joint_jump=pcfg.cartesian_max_joint_jump, check_from=1e-9)  # fmt: skip
        transit, q_drop, where = _transit_path(lift[-1], scene, kin, cfg, opts, drop, in_tcp_frame(held, T_now))
        scene.detach_object()
        home_path = _path("home", plan_joint_path, scene, q_drop, home, opts)
        later = {
            "lift": Stage("lift", "arm", _time("lift", lift, lim, True, pcfg, pcfg.approach_speed_scale)),
            "transit": Stage("transit", "arm", _time("transit", transit, lim, False, pcfg, pcfg.carry_speed_scale)),
            "home": Stage("home", "arm", _time("home", home_path, lim, False, pcfg)),
        }
    except _Fail as f:
        return Rejection(plan.grasp, f.reason, f.stage, f.detail)
    finally:
        scene.restore(state)
    stages = [later.get(st.name, st) for st in plan.stages]
    return GraspPlan(plan.grasp, stages, q_now, T_now, plan.object_box, dict(plan.timings), plan.grasp_shift,
                     plan.target_points, plan.opening, where)  # fmt: skip


def plan_first_feasible(
    ranked_grasps: list[Grasp],
    q_current: FloatArray,
    scene: PlanningScene,
    cfg: object,
    *,
    hand: HandGeometry = ROBOTIQ_2F85,
    max_candidates: int | None = None,
    limits: ArmLimits | None = None,
) -> tuple[GraspPlan | None, list[Rejection]]:
    """The first grasp (in the given order) with IK, a collision-free plan and valid
    trajectories; every grasp tried before it comes back with the reason it was rejected.
    ``limits``: default from the config; ``arm_limits_from_specs(cell.arm.specs)`` plans against
    the arm actually connected."""
    lim = limits or arm_limits_from_config(scene.kin, cfg)
    rejections: list[Rejection] = []
    for g in ranked_grasps[:max_candidates]:
        res = plan_grasp(g, q_current, scene, cfg, hand=hand, limits=lim)
        if isinstance(res, GraspPlan):
            return res, rejections
        rejections.append(res)
    return None, rejections


def plan_joint_motion(
    scene: PlanningScene, q_start: FloatArray, q_goal: FloatArray, cfg: object, limits: ArmLimits | None = None
) -> JointTrajectory:
    """A collision-free, TOPP-RA-timed joint motion (e.g. back home after a failed verify), within
    ``limits`` (the arm's own, ``arm_limits_from_specs``) or else the config's. Raises PathError or
    TimingError."""
    pcfg = cfg.planning  # type: ignore[attr-defined]
    lim = limits or arm_limits_from_config(scene.kin, cfg)
    opts = PathOptions(pcfg.edge_resolution, pcfg.planner_timeout, seed=pcfg.planner_seed, planner=pcfg.planner)
    path = plan_joint_path(scene, q_start, q_goal, opts)
    limits = Limits(lim.velocity_limits, lim.acceleration_limits, lim.control_rate_hz)
    traj = time_path(np.stack(path), limits, gridpoints=pcfg.gridpoints_per_segment, joint_names=lim.joint_names)
    check_limits(traj, lim, current=np.asarray(q_start, float))
    return traj
