"""Planning: scene, joint/Cartesian paths, TOPP-RA timing, the staged grasp motion, verify.

All real: pinocchio, python-fcl, octomap, OMPL, toppra. No simulator here (see test_pick_e2e.py)."""

from __future__ import annotations

import numpy as np
import pytest

from cell.config import CellConfig
from cell.grasping.hand import ROBOTIQ_2F85
from cell.planning.grasp_motion import (
    REASONS,
    ArmLimits,
    GraspPlan,
    Rejection,
    arm_limits_from_config,
    grasp_tcp_pose,
    plan_first_feasible,
    plan_grasp,
)
from cell.planning.kinematics import Kinematics, kinematics_from_config
from cell.planning.paths import PathError, PathOptions, cartesian_line, edge_free, plan_joint_path
from cell.planning.scene import Box, PlanningScene, scene_from_config
from cell.planning.timing import Limits, TimingError, check_limits, time_path
from cell.types import Grasp
from robots.errors import InvalidTrajectoryError
from robots.trajectory_check import check_trajectory
from robots.types import ArmSpecs


@pytest.fixture(scope="module")
def cfg() -> CellConfig:
    return CellConfig()


@pytest.fixture(scope="module")
def kin(cfg: CellConfig) -> Kinematics:
    return kinematics_from_config(cfg)


def cube_points(center: np.ndarray, size: float, n: int = 3000, seed: int = 0) -> np.ndarray:
    """Points on the faces of a cube (what a cloud of an observed box looks like, all sides)."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-size / 2, size / 2, (n, 3))
    ax = rng.integers(0, 3, n)
    p[np.arange(n), ax] = np.where(rng.uniform(size=n) < 0.5, -size / 2, size / 2)
    return p + center


def top_down_grasp(x: float, y: float, tcp_z: float, yaw: float = 0.0, width: float = 0.06) -> Grasp:
    """A grasp whose TCP (pad centre) is at (x, y, tcp_z), approaching straight down."""
    T = np.eye(4)
    T[:3, 0] = (0.0, 0.0, -1.0)
    T[:3, 1] = (np.cos(yaw), np.sin(yaw), 0.0)
    T[:3, 2] = np.cross(T[:3, 0], T[:3, 1])
    T[:3, 3] = (x, y, tcp_z + ROBOTIQ_2F85.tcp_offset)
    return Grasp(T, width)


@pytest.fixture(scope="module")
def cube_scene(kin: Kinematics, cfg: CellConfig) -> PlanningScene:
    return scene_from_config(kin, cfg, cube_points(np.array([0.5, 0.0, 0.025]), 0.05))


# ---------------------------------------------------------------------- timing
def test_toppra_random_paths_within_limits(cfg: CellConfig, kin: Kinematics) -> None:
    lim = arm_limits_from_config(kin, cfg)
    specs = ArmSpecs(
        lim.joint_names,
        lim.lower_limits,
        lim.upper_limits,
        lim.velocity_limits,
        lim.acceleration_limits,
        lim.control_rate_hz,
    )
    limits = Limits(lim.velocity_limits, lim.acceleration_limits, lim.control_rate_hz)
    rng = np.random.default_rng(5)
    dt = 1.0 / lim.control_rate_hz
    for smooth in (False, True):
        for _ in range(6):
            n = int(rng.integers(2, 6)) if not smooth else 25
            step = 0.6 if not smooth else 0.03
            W = np.asarray(cfg.robot.home) + np.cumsum(rng.normal(0.0, step, (n, 6)), axis=0)
            W = np.clip(W, lim.lower_limits + 0.1, lim.upper_limits - 0.1)
            traj = time_path(W, limits, smooth=smooth, joint_names=lim.joint_names)
            check_trajectory(traj, specs)  # raises on any violation
            assert np.all(np.abs(traj.velocities) <= lim.velocity_limits * (1 + 1e-6))
            assert np.all(np.abs(traj.accelerations) <= lim.acceleration_limits * (1 + 1e-6))
            assert np.allclose(np.diff(traj.times), dt)
            assert np.allclose(traj.positions[0], W[0]) and np.allclose(traj.positions[-1], W[-1])
            assert np.allclose(traj.velocities[[0, -1]], 0.0)
            if not smooth:  # stops exactly on every vertex of the checked path
                for w in W:
                    assert np.min(np.max(np.abs(traj.positions - w), axis=1)) < 1e-9


def test_limit_check_refuses_violations(cfg: CellConfig, kin: Kinematics) -> None:
    lim = arm_limits_from_config(kin, cfg)
    traj = time_path(
        np.stack([np.zeros(6), np.full(6, 2.0)]),
        Limits(lim.velocity_limits * 3, lim.acceleration_limits * 3, lim.control_rate_hz),
    )
    with pytest.raises(TimingError, match="velocity limit"):
        check_limits(traj, lim)


# ---------------------------------------------------------------------- scene
def test_scene_table_self_and_octree(kin: Kinematics, cfg: CellConfig, cube_scene: PlanningScene) -> None:
    home = np.asarray(cfg.robot.home)
    assert cube_scene.collisions(home) == []
    # TCP 2 cm under the table top: the gripper hits the table
    q = kin.ik_nearest(grasp_tcp_pose(top_down_grasp(0.7, 0.3, -0.02)), home)
    assert q is not None
    assert any(other == "table" for _, other in cube_scene.collisions(q))
    # the arm folded onto itself: a self-collision between two robot links
    folded = np.array([0.0, -1.57, 3.0, -1.57, 0.0, 0.0])
    hits = cube_scene.collisions(folded)
    names = {g.name for g in cube_scene.geoms}
    assert any(a in names and b in names for a, b in hits), hits
    # the observed cube (octree voxels): one open finger through the middle of the cube
    q = kin.ik_nearest(grasp_tcp_pose(top_down_grasp(0.5, 0.043, 0.03, yaw=np.pi / 2)), home)
    assert q is not None and any(o == "observed" for _, o in cube_scene.collisions(q))


def test_finger_contact_and_attach_are_explicit(kin: Kinematics, cfg: CellConfig) -> None:
    scene = scene_from_config(kin, cfg, cube_points(np.array([0.5, 0.0, 0.025]), 0.05))
    home = np.asarray(cfg.robot.home)
    g = top_down_grasp(0.5, 0.025, 0.03, yaw=np.pi / 2, width=0.05)  # off centre: a finger in the cube
    q = kin.ik_nearest(grasp_tcp_pose(g), home)
    assert scene.in_collision(q)
    from cell.planning.grasp_motion import contact_region

    scene.allow_finger_contact(contact_region(g, ROBOTIQ_2F85, 0.03))
    assert not scene.in_collision(q)
    scene.clear_finger_contact()
    assert scene.in_collision(q)
    # attach: the cube's points leave the octree and move with the TCP
    n_before = len(scene.observed_points)
    box = scene.attach_object(kin.fk(q), points=scene.observed_points.copy())
    assert len(scene.observed_points) < n_before // 10
    assert not scene.in_collision(q)
    assert max(box.size) < 0.08
    # a long attached object reaches an obstacle that the gripper itself is far from
    scene.detach_object()
    T_tcp = kin.fk(q)
    Tb = np.eye(4)
    Tb[:3, 3] = T_tcp[:3, 3] + (0.2, 0.0, 0.0)
    scene.attach_object(T_tcp, box=Box(Tb, (0.3, 0.04, 0.04)))
    To = np.eye(4)
    To[:3, 3] = T_tcp[:3, 3] + (0.32, 0.0, 0.0)
    scene.add_box("post", (0.05, 0.05, 0.05), To)
    hits = scene.collisions(q)
    assert hits == [("attached_object", "post")]
    scene.detach_object()
    assert scene.collisions(q) == []


def _bin_boxes_world(sim: object) -> list[tuple[np.ndarray, np.ndarray]]:
    """World AABBs of the sim bin's five boxes (its floor and walls), sorted."""
    import pybullet as pb

    pos, quat = pb.getBasePositionAndOrientation(sim.bin_id, physicsClientId=sim.client)  # type: ignore[attr-defined]
    out = []
    for shape in pb.getCollisionShapeData(sim.bin_id, -1, physicsClientId=sim.client):  # type: ignore[attr-defined]
        half, off = np.asarray(shape[3]) / 2, np.asarray(shape[5])
        c = np.asarray(pos) + np.asarray(pb.getMatrixFromQuaternion(quat)).reshape(3, 3) @ off
        out.append((np.round(c - half, 6), np.round(c + half, 6)))
    return sorted(out, key=lambda b: (tuple(b[0]), tuple(b[1])))


def _bin_boxes_planning(scene: object) -> list[tuple[np.ndarray, np.ndarray]]:
    out = [(np.round(o.lo, 6), np.round(o.hi, 6)) for o in scene.static if o.name.startswith("bin_")]  # type: ignore[attr-defined]
    return sorted(out, key=lambda b: (tuple(b[0]), tuple(b[1])))


@pytest.mark.parametrize(
    "override",
    [{}, {"bin_center": (0.40, 0.35, 0.02), "bin_size": (0.30, 0.26, 0.12), "bin_wall": 0.015, "table_top_z": 0.02}],
    ids=["defaults", "override"],
)
def test_scene_matches_sim_world(kin: Kinematics, override: dict) -> None:
    """The planner's table and bin are where the simulator builds them: one [world] section, with
    defaults and with an override (there is no second copy to drift)."""
    from robots.sim import world as W

    cfg = CellConfig.model_validate({"world": override, "planning": {"bin_padding": 0.0}})
    assert not hasattr(cfg.planning, "bin_center")  # the geometry lives only in [world]
    sim = W.SimWorld(cfg)
    try:
        scene = scene_from_config(kin, cfg)
        sim_boxes, plan_boxes = _bin_boxes_world(sim), _bin_boxes_planning(scene)
        assert len(sim_boxes) == len(plan_boxes) == 5
        for (a0, a1), (b0, b1) in zip(sim_boxes, plan_boxes, strict=True):
            np.testing.assert_allclose(a0, b0, atol=1e-6)
            np.testing.assert_allclose(a1, b1, atol=1e-6)
        # with the padding (planning.bin_padding) every box is that much larger on every side
        pad = CellConfig().planning.bin_padding
        padded = _bin_boxes_planning(scene_from_config(kin, cfg.model_copy(update={"planning": CellConfig().planning})))
        for (a0, a1), (b0, b1) in zip(sim_boxes, padded, strict=True):
            np.testing.assert_allclose(np.asarray(a0) - pad, b0, atol=1e-6)
            np.testing.assert_allclose(np.asarray(a1) + pad, b1, atol=1e-6)
        np.testing.assert_allclose(sim.bin_pose[:3, 3], cfg.world.bin_center)
        assert sim.table_height == cfg.world.table_top_z
        lo, hi = sim.aabb(sim.table_id)
        x0, x1, y0, y1 = cfg.world.table_extent
        np.testing.assert_allclose(
            [lo[0], hi[0], lo[1], hi[1], hi[2]], [x0, x1, y0, y1, cfg.world.table_top_z], atol=0.03
        )
        table = next(o for o in scene.static if o.name == "table")
        assert table.hi[2] == pytest.approx(cfg.world.table_top_z)
    finally:
        sim.close()


# ---------------------------------------------------------------------- paths
def test_path_around_box_obstacle(kin: Kinematics, cfg: CellConfig) -> None:
    scene = scene_from_config(kin, cfg)
    home = np.asarray(cfg.robot.home)
    T = kin.fk(home)
    T[:3, 3] = (0.45, -0.35, 0.15)
    q_goal = kin.ik_nearest(T, home)
    assert q_goal is not None and edge_free(scene, home, q_goal, 0.02)
    # a box where the straight joint-space line passes
    mid = kin.fk((home + q_goal) / 2)[:3, 3]
    B = np.eye(4)
    B[:3, 3] = mid
    scene.add_box("obstacle", (0.15, 0.15, 0.15), B)
    assert not edge_free(scene, home, q_goal, 0.02)
    path = plan_joint_path(scene, home, q_goal, PathOptions(timeout=60.0, seed=1))
    assert len(path) > 2
    # seeded per query: the same query gives the same path, whatever OMPL did in between
    plan_joint_path(scene, home, q_goal, PathOptions(timeout=60.0, seed=2))
    again = plan_joint_path(scene, home, q_goal, PathOptions(timeout=60.0, seed=1))
    assert len(again) == len(path) and all(np.array_equal(a, b) for a, b in zip(again, path, strict=True))
    assert np.allclose(path[0], home) and np.allclose(path[-1], q_goal)
    for a, b in zip(path[:-1], path[1:], strict=True):
        assert edge_free(scene, a, b, 0.02)
    # no time to search: the reason says so
    with pytest.raises(PathError) as exc:
        plan_joint_path(scene, home, q_goal, PathOptions(timeout=1e-5, seed=1))
    assert exc.value.reason == "planning_timeout"
    # a goal inside the obstacle is refused with the reason
    T[:3, 3] = mid
    q_bad = kin.ik_nearest(T, home)
    if q_bad is not None:
        with pytest.raises(PathError) as exc:
            plan_joint_path(scene, home, q_bad, PathOptions(timeout=0.5))
        assert exc.value.reason == "in_collision"


def test_cartesian_line_is_straight(kin: Kinematics, cfg: CellConfig) -> None:
    home = np.asarray(cfg.robot.home)
    T0 = kin.fk(home)
    T1 = T0.copy()
    T1[:3, 3] += (0.05, -0.08, -0.12)
    path = cartesian_line(kin, None, home, T1, step=0.005)
    d = T1[:3, 3] - T0[:3, 3]
    for q in path:
        p = kin.fk(q)
        off = (p[:3, 3] - T0[:3, 3]) - d * ((p[:3, 3] - T0[:3, 3]) @ d) / (d @ d)
        assert np.linalg.norm(off) < 1e-4
        assert np.allclose(p[:3, :3], T0[:3, :3], atol=1e-3)
    assert np.allclose(kin.fk(path[-1])[:3, 3], T1[:3, 3], atol=1e-4)


# ---------------------------------------------------------------------- grasp motion
def test_grasp_plan_stages_and_frames(kin: Kinematics, cfg: CellConfig, cube_scene: PlanningScene) -> None:
    g = top_down_grasp(0.5, 0.0, 0.03, yaw=0.3, width=0.05)
    before = cube_scene.snapshot()
    plan = plan_grasp(g, np.asarray(cfg.robot.home), cube_scene, cfg)
    assert isinstance(plan, GraspPlan), str(plan)
    assert cube_scene.snapshot()[0] is before[0]  # the scene is left as found
    assert [s.name for s in plan.stages] == [
        "open",
        "pre_grasp",
        "approach",
        "close",
        "lift",
        "transit",
        "release",
        "home",
    ]
    lim = arm_limits_from_config(kin, cfg)
    q = np.asarray(cfg.robot.home)
    for st in plan.stages:
        if st.trajectory is None:
            continue
        check_limits(st.trajectory, lim, current=q)  # each stage starts where the last ended
        q = st.trajectory.positions[-1]
    assert np.allclose(q, cfg.robot.home, atol=1e-6)
    # the approach ends on the grasp: TCP = grasp frame shifted tcp_offset along approach, backed
    # off so that the closed fingertips (the linkage lifts them closing_rise) clear the table
    h = ROBOTIQ_2F85
    tip_z = g.position[2] - (h.finger_length + h.closing_rise) + plan.grasp_shift
    assert plan.grasp_shift > 0 and abs(tip_z - cfg.planning.tip_clearance) < 1e-6
    q_g = plan.stage("approach").trajectory.positions[-1]
    T = kin.fk(q_g)
    assert np.allclose(T[:3, 3], g.position + g.approach * (h.tcp_offset - plan.grasp_shift), atol=1e-4)
    assert np.allclose(T[:3, 0], g.approach, atol=1e-3)
    assert abs(abs(T[:3, 1] @ g.closing) - 1.0) < 1e-3  # same closing line (either jaw order)
    # and it is a straight line along the approach axis, from approach_offset behind
    q_pre = plan.stage("approach").trajectory.positions[0]
    d = kin.fk(q_pre)[:3, 3] - T[:3, 3]
    assert np.allclose(d, -g.approach * cfg.planning.approach_offset, atol=1e-3)
    # the lift goes straight up
    q_lift = plan.stage("lift").trajectory.positions[-1]
    assert np.allclose(kin.fk(q_lift)[:3, 3] - T[:3, 3], (0, 0, cfg.planning.lift_height), atol=1e-3)
    # the drop is above the bin
    q_drop = plan.stage("transit").trajectory.positions[-1]
    p = kin.fk(q_drop)[:3, 3]
    assert np.allclose(p[:2], cfg.world.bin_center[:2], atol=1e-3) and p[2] > cfg.world.bin_size[2]


def test_rejections_name_their_reason(kin: Kinematics, cfg: CellConfig, cube_scene: PlanningScene) -> None:
    home = np.asarray(cfg.robot.home)
    far = top_down_grasp(1.6, 0.0, 0.05)
    below = top_down_grasp(0.7, 0.3, -0.03)  # into the table
    good = top_down_grasp(0.5, 0.0, 0.03, width=0.05)
    r = plan_grasp(far, home, cube_scene, cfg)
    assert isinstance(r, Rejection) and r.reason == "no_ik" and "reach" in r.detail
    r = plan_grasp(below, home, cube_scene, cfg)
    assert isinstance(r, Rejection) and r.reason == "in_collision" and "table" in r.detail
    plan, rejections = plan_first_feasible([far, below, good], home, cube_scene, cfg)
    assert isinstance(plan, GraspPlan) and plan.grasp is good
    assert [x.reason for x in rejections] == ["no_ik", "in_collision"]
    assert all(x.reason in REASONS for x in rejections)
    # narrower position limits than the planned motion: a limit violation, refused before motion
    lim = arm_limits_from_config(kin, cfg)
    tight = ArmLimits(
        lim.joint_names,
        lim.lower_limits,
        np.minimum(lim.upper_limits, home + 0.01),
        lim.velocity_limits,
        lim.acceleration_limits,
        lim.control_rate_hz,
    )
    r = plan_grasp(good, home, cube_scene, cfg, limits=tight)
    assert isinstance(r, Rejection) and r.reason == "limit_violation" and "position limit" in r.detail


def test_planning_is_deterministic(kin: Kinematics, cfg: CellConfig) -> None:
    pts = cube_points(np.array([0.5, 0.0, 0.025]), 0.05)
    a = plan_grasp(top_down_grasp(0.5, 0.0, 0.03), np.asarray(cfg.robot.home), scene_from_config(kin, cfg, pts), cfg)
    b = plan_grasp(top_down_grasp(0.5, 0.0, 0.03), np.asarray(cfg.robot.home), scene_from_config(kin, cfg, pts), cfg)
    assert isinstance(a, GraspPlan) and isinstance(b, GraspPlan)
    for sa, sb in zip(a.stages, b.stages, strict=True):
        if sa.trajectory is not None:
            assert np.array_equal(sa.trajectory.positions, sb.trajectory.positions)


def test_box_helpers() -> None:
    T = np.eye(4)
    T[:3, 3] = (1.0, 2.0, 3.0)
    b = Box(T, (0.2, 0.4, 0.6))
    pts = np.array([[1.0, 2.0, 3.0], [1.11, 2.0, 3.0], [1.0, 2.19, 3.29]])
    assert b.contains(pts).tolist() == [True, False, True]
    with pytest.raises(InvalidTrajectoryError):
        check_trajectory(
            time_path(np.stack([np.zeros(6), np.ones(6)]), Limits(np.ones(6), np.ones(6), 100.0)),
            ArmSpecs(tuple("abcdef"), -np.ones(6) * 0.5, np.ones(6) * 0.5, np.ones(6), np.ones(6), 100.0),
        )


def test_malformed_input_is_refused_clearly(cfg: CellConfig, cube_scene: PlanningScene) -> None:
    home = np.asarray(cfg.robot.home)
    bad = top_down_grasp(0.5, 0.0, 0.03)
    bad.T_world_grasp[0, 0] = np.nan
    with pytest.raises(ValueError, match="T_world_grasp"):
        plan_grasp(bad, home, cube_scene, cfg)
    skew = top_down_grasp(0.5, 0.0, 0.03)
    skew.T_world_grasp[:3, :3] *= 2.0
    with pytest.raises(ValueError, match="orthonormal"):
        plan_grasp(skew, home, cube_scene, cfg)
    with pytest.raises(ValueError, match="q_current"):
        plan_grasp(top_down_grasp(0.5, 0.0, 0.03), home[:5], cube_scene, cfg)


def _tilted_grasp(x: float, width: float = 0.06) -> Grasp:
    """A grasp from 45 degrees (approach toward +x and down), closing along y, its TCP at the
    middle of a 5 cm cube resting on the table at (x, 0)."""
    T = np.eye(4)
    T[:3, 0] = np.array([1.0, 0.0, -1.0]) / np.sqrt(2.0)
    T[:3, 1] = (0.0, 1.0, 0.0)
    T[:3, 2] = np.cross(T[:3, 0], T[:3, 1])
    T[:3, 3] = np.array([x, 0.0, 0.03]) - ROBOTIQ_2F85.tcp_offset * T[:3, 0]
    return Grasp(T, width)


def test_a_tilted_grasp_lifts_its_object_off_the_table_with_its_points(kin: Kinematics, cfg: CellConfig) -> None:
    # the attached box (the points between the jaws plus a margin, turned with the hand) reaches
    # into the table when the jaws close on an object resting on it; straight up it only leaves
    # it, so the lift may start there. The plan keeps the target's points (the guarded approach
    # counts them between the jaws to close early)
    from cell.execution.approach import points_between_jaws

    scene = scene_from_config(kin, cfg, cube_points(np.array([0.5, 0.0, 0.025]), 0.05))
    plan = plan_grasp(_tilted_grasp(0.5), np.asarray(cfg.robot.home), scene, cfg)
    assert isinstance(plan, GraspPlan), str(plan)
    assert points_between_jaws(plan.target_points, plan.T_world_tcp, plan.grasp.width) >= 100
    q_lift = plan.stage("lift").trajectory.positions
    z = [kin.fk(q)[2, 3] for q in q_lift]
    assert z[-1] - z[0] >= cfg.planning.lift_height - 1e-3 and np.all(np.diff(z) >= -1e-4)
    # allowing the table is for the lift only: the same box held still at the close touches it
    scene.attach_object(plan.T_world_tcp, box=plan.object_box)
    try:
        assert ("attached_object", "table") in scene.collisions(plan.q_grasp)
        with scene.attached_may_touch("table"):
            assert ("attached_object", "table") not in scene.collisions(plan.q_grasp)
        assert ("attached_object", "table") in scene.collisions(plan.q_grasp)
    finally:
        scene.detach_object()


def test_a_failed_ik_candidate_leaves_the_scene_as_perceived_for_the_next(kin: Kinematics, cfg: CellConfig) -> None:
    # every candidate attaches the target (its points leave the observed scene), then fails: a
    # lift far out of reach. The next candidate, and the caller, must find the scene as perceived
    import cell.planning.grasp_motion as gm

    scene = scene_from_config(kin, cfg, cube_points(np.array([0.5, 0.0, 0.025]), 0.05))
    n = len(scene.observed_points)
    high = cfg.model_copy(update={"planning": cfg.planning.model_copy(update={"lift_height": 1.0, "ik_candidates": 2})})
    pcfg = high.planning
    lim = arm_limits_from_config(kin, high)
    opts = gm.PathOptions(pcfg.edge_resolution, pcfg.planner_timeout, seed=pcfg.planner_seed, planner=pcfg.planner)
    home = np.asarray(cfg.robot.home, float)
    with pytest.raises(gm._Fail) as err:
        gm._plan(_tilted_grasp(0.5), home, home, scene, kin, pcfg, high, ROBOTIQ_2F85, lim, opts, {})
    assert err.value.stage == "lift", err.value
    assert len(scene.observed_points) == n and scene.attached is None


def box_points(center: np.ndarray, size: tuple[float, float, float], n: int = 6000, seed: int = 0) -> np.ndarray:
    """Points on the faces of a box of ``size`` (x, y, z), axis-aligned at ``center``."""
    rng = np.random.default_rng(seed)
    half = np.asarray(size) / 2
    p = rng.uniform(-half, half, (n, 3))
    ax = rng.integers(0, 3, n)
    p[np.arange(n), ax] = np.where(rng.uniform(size=n) < 0.5, -half[ax], half[ax])
    return p + center


def test_the_rest_of_a_long_object_is_no_obstacle_to_its_own_lift(kin: Kinematics, cfg: CellConfig) -> None:
    # a 30 cm bar grasped from 45 degrees across its middle: the attached box holds the part
    # within attach_half_height of the pads, turned with the hand; the rest of the bar stays in
    # the observed scene beside that slanted box, and goes up with it
    scene = scene_from_config(kin, cfg, box_points(np.array([0.5, 0.0, 0.02]), (0.3, 0.04, 0.04)))
    n = len(scene.observed_points)
    plan = plan_grasp(_tilted_grasp(0.5), np.asarray(cfg.robot.home), scene, cfg)
    assert isinstance(plan, GraspPlan), str(plan)
    z = [kin.fk(q)[2, 3] for q in plan.stage("lift").trajectory.positions]
    assert z[-1] - z[0] >= cfg.planning.lift_height - 1e-3
    # the bar's ends are obstacles again for everything after the lift: the scene is as perceived
    assert len(scene.observed_points) == n


@pytest.mark.parametrize("sample", [0, 1, 2])
@pytest.mark.parametrize("off", [1e-7, 1e-5, 3e-4])
def test_a_back_off_from_a_stop_near_the_approach_start_can_be_timed(sample: int, off: float) -> None:
    # a contact 4 mm into the approach (a procedural pile): the arm stopped a hair past an approach
    # sample; a spline through the stop and that sample had no TOPP-RA timing and the round faulted
    from cell.execution.approach import MIN_SPACING, retrace_path

    q0 = np.array([0.5, -1.7, 1.6, -1.4, -1.57, 0.0])
    approach = q0 + np.arange(60)[:, None] * np.array([0.001, 0.002, -0.001, 0.0005, 0.0, 0.001])
    q_now = approach[sample] + off * np.array([1.0, -1.0, 1.0, 0.0, 1.0, 0.0])
    path = retrace_path(q_now, approach, sample)
    np.testing.assert_array_equal(path[0], q_now)
    if np.linalg.norm(q_now - approach[0]) < MIN_SPACING:
        assert len(path) == 1  # already at the start: no motion
    else:
        np.testing.assert_array_equal(path[-1], approach[0])  # back at the approach's start
        assert np.linalg.norm(np.diff(path, axis=0), axis=1).min() >= MIN_SPACING
    traj = time_path(path, Limits(np.full(6, 1.5), np.full(6, 5.0), 125.0), smooth=True)
    np.testing.assert_allclose(traj.positions[-1], path[-1], atol=1e-9)


def test_a_long_back_off_keeps_to_the_approach_samples() -> None:
    from cell.execution.approach import retrace_path

    approach = np.linspace(0.0, 1.0, 200)[:, None] * np.ones(6)
    path = retrace_path(approach[150] + 1e-6, approach, 150)
    assert 20 <= len(path) <= 30
    assert all(np.isclose(approach, q).all(axis=1).any() for q in path[1:])  # the checked samples
    assert np.all(np.diff(path[:, 0]) < 0)  # straight back, no turn


def test_timing_samples_toppras_const_accel_output() -> None:
    """The sampled trajectory is TOPP-RA's ParametrizeConstAccel output, evaluated here for all
    samples at once (toppra's own evaluator loops over them in Python)."""
    import toppra as ta
    import toppra.algorithm as algo

    from cell.planning.timing import _constraints, _toppra_segment

    rng = np.random.default_rng(5)
    lim = Limits(np.full(6, 2.0), np.full(6, 6.0), 250.0)
    for n in (2, 4, 12):
        W = np.cumsum(rng.normal(0, 0.2, (n, 6)), axis=0)
        ours = _toppra_segment(W, lim, 20)
        d = np.linalg.norm(np.diff(W, axis=0), axis=1)
        ss = np.concatenate([[0.0], np.cumsum(d)]) / d.sum()
        grid = np.linspace(0.0, 1.0, 8 if n == 2 else max(20, 2 * n + 1))
        inst = algo.TOPPRA(list(_constraints(lim)), ta.SplineInterpolator(ss, W), gridpoints=grid,
                           parametrizer="ParametrizeConstAccel")  # fmt: skip
        theirs = inst.compute_trajectory(0.0, 0.0)
        assert theirs is not None and ours.duration == pytest.approx(theirs.duration, abs=1e-12)
        t = np.linspace(0.0, ours.duration, 97)
        for order, got in enumerate(ours.sample(t)):
            np.testing.assert_allclose(got, theirs(t, order), atol=1e-10)


def test_a_cell_far_from_the_world_origin_keeps_its_floor_and_staging() -> None:
    """A lab's world origin may be a room corner: the floors were centred on the origin (4 m in the
    planner, 6 m in the simulator) and objects were staged at a fixed point, inside a cell built there."""
    from cell.config import load_config
    from cell.experiment.sim.scenes import build_scene, scene_rng
    from cell.planning.kinematics import kinematics_from_config
    from robots.sim import world as W

    dx = 5.0
    cfg = load_config(
        overrides=[
            f"robot.base_position=[{dx},0,0]",
            f"world.table_extent=[{dx + 0.15},{dx + 1.05},-0.6,0.6]",
            f"world.bin_center=[{dx + 0.32},-0.4,0]",
            f"world.work_area_center=[{dx + 0.5},0]",
            f"camera.eye=[{dx + 0.95},0,0.75]",
            f"camera.target=[{dx + 0.5},0,0]",
            "scene.objects=3",
            "scene.seed=1",
        ]
    )
    scene = scene_from_config(kinematics_from_config(cfg), cfg)
    floor = next(o for o in scene.static if o.name == "floor")
    assert floor.lo[0] < dx < floor.hi[0] and floor.lo[0] < dx + 1.05 < floor.hi[0]
    sim = W.SimWorld(cfg)
    try:
        lo, hi = sim.aabb(sim.floor_id)
        assert lo[0] < dx and dx + 1.05 < hi[0]
        objs = build_scene(sim, cfg.scene, scene_rng(cfg.scene.seed))
        assert len(objs) == 3
        for o in objs:
            c = np.mean(sim.aabb(o.body_id), axis=0)
            assert abs(c[0] - (dx + 0.5)) < 0.2 and abs(c[1]) < 0.2 and c[2] > 0, c  # in the work area
    finally:
        sim.close()
