"""End to end in the PyBullet cell: camera frame -> perception -> GPG candidates (the sampler) ->
ranked (most vertical approach first) -> plan_first_feasible -> execute_grasp_plan on the HAL -> verify.

Success is judged by the simulator's ground truth (the object's pose inside the bin), recorded
here as the label only; the pipeline itself sees only the camera and the robot's own signals."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from cell.config import CellConfig
from cell.execution.run_plan import GRASP_STAGES, execute_grasp_plan
from cell.execution.verify import verify_hold
from cell.experiment.sim.contact import SimContactPolicy
from cell.grasping.hand import ROBOTIQ_2F85
from cell.planning.grasp_motion import plan_first_feasible
from cell.planning.kinematics import kinematics_from_config
from cell.planning.scene import scene_from_config
from robots.sim import backend, objects


def _ycb_dir() -> Path | None:
    env = os.environ.get("CELL_YCB_DIR")
    p = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "ycb"
    return p if p.is_dir() else None


def _ranked_candidates(cell, cfg: CellConfig, rank: str, seed: int = 0) -> tuple[list, object]:  # type: ignore[no-untyped-def]
    from cell.grasping.gpg import sample_grasps
    from cell.perception import process_frame

    per = process_frame(cell.camera.capture(), cfg.perception)
    assert per.ok, per.reason
    grasps = sample_grasps(per.cloud, per.plane, ROBOTIQ_2F85, cfg.sampling, np.random.default_rng(seed))
    assert grasps, "the sampler found no candidates"
    if rank == "vertical":
        # most vertical approach first (then the sampler's order): a plain geometric rule, since
        # this tests planning and execution rather than a learned scorer
        grasps = sorted(grasps, key=lambda g: round(float(g.approach[2]), 1))
    else:
        from cell import scoring
        scores = np.asarray(scoring.make_scorer(rank, cfg.scoring)(grasps, per.cloud))
        grasps = [grasps[i] for i in np.argsort(-scores, kind="stable")]
    return grasps, per


def _in_bin(world, body_id: int) -> bool:  # type: ignore[no-untyped-def]
    p = world.object_pose(body_id)[:3, 3]
    b = world.bin_pose[:3, 3]
    size = world.config.world.bin_size
    half = np.asarray(size[:2]) / 2
    return bool(np.all(np.abs(p[:2] - b[:2]) < half) and p[2] < b[2] + size[2])


def _pick(name: str, library: str, quat=(0.0, 0.0, 0.0, 1.0), attempts: int = 1, objects_dir=None, rank="vertical"):  # type: ignore[no-untyped-def]
    cfg = CellConfig()
    cell = backend.make_backend(cfg)
    try:
        world = cell.world
        spec = objects.find_object(objects.list_objects(library, objects_dir), name)
        obj = world.add_object(spec, (0.5, 0.0, 0.06), quat)
        world.step(480)
        grasps, per = _ranked_candidates(cell, cfg, rank)
        kin = kinematics_from_config(cfg)
        scene = scene_from_config(kin, cfg, per.scene_cloud)
        snap = world.snapshot()
        outcomes = []
        start = 0
        for _ in range(attempts):
            world.restore(snap)
            plan, rejections = plan_first_feasible(grasps[start : start + 10], cell.arm.joint_positions(), scene, cfg)
            assert plan is not None, [str(r) for r in rejections]
            start += len(rejections) + 1
            res = execute_grasp_plan(plan, cell, cfg, contact=SimContactPolicy(cell.controls, lambda: [obj.body_id]))
            outcomes.append((res, _in_bin(world, obj.body_id), cell.arm.joint_positions()))
            if outcomes[-1][1]:
                break
        return cfg, outcomes
    finally:
        cell.close()


@pytest.mark.slow
def test_pick_primitive_cube_into_bin() -> None:
    """A 5 cm cube, from sampled candidates (GPG, most vertical first), planned and executed stage
    by stage; up to 3 attempts as in a clutter round."""
    cfg, outcomes = _pick("cube_50", "primitives", attempts=3)
    res, in_bin, q_end = outcomes[-1]
    assert res.completed, res.reason
    assert res.verify is not None and res.verify.holding, res.verify
    assert res.gripper is not None and res.gripper.object_detected
    assert in_bin, "the cube did not end up in the bin"
    assert np.allclose(q_end, cfg.robot.home, atol=0.01)  # and the arm is home again
    assert set(res.trajectories) >= {"pre_grasp", "approach", "lift", "transit", "home"}


def test_verify_on_an_empty_gripper() -> None:
    """Closing on nothing: verify says so from the width alone (no simulator truth)."""
    cfg = CellConfig()
    cell = backend.make_backend(cfg)
    try:
        cell.gripper.open()
        closed = cell.gripper.close()
        v = verify_hold(cell.gripper, cell.clock, closed, cfg.planning)
        assert not v.holding and "closed" in v.reason
        cell.gripper.open()
        v = verify_hold(cell.gripper, cell.clock, None, cfg.planning)
        assert not v.holding and "open" in v.reason
    finally:
        cell.close()


@pytest.mark.slow
@pytest.mark.ycb
def test_pick_ycb_mug_into_bin() -> None:
    """The YCB mug lying on its side (upright, the sampler's rim grasps jam on the simulator's
    convex pieces that fill the cup: see docs/planning.md), candidates ranked by the antipodal
    scorer; up to 3 attempts like a round."""
    ycb = _ycb_dir()
    if ycb is None:
        pytest.skip("YCB objects not found (../shared/ycb or CELL_YCB_DIR)")
    _, outcomes = _pick(
        "mug", "ycb", quat=(0.7071068, 0.0, 0.0, 0.7071068), attempts=3, objects_dir=ycb, rank="antipodal"
    )
    assert any(in_bin for _, in_bin, _ in outcomes), [o[0].reason for o in outcomes]
    for res, in_bin, _ in outcomes:  # a failed attempt says what stopped it, with its evidence
        assert res.reason
        if not res.completed:
            if res.failed_stage == "verify":
                assert res.verify is not None and not res.verify.holding and not in_bin
            else:
                assert res.error is not None or res.failed_stage in res.results, res.reason


def test_planner_limits_match_the_sim_arm() -> None:
    """What the planner plans against is what the simulated arm accepts."""
    from cell.planning.grasp_motion import arm_limits_from_config, arm_limits_from_specs

    cfg = CellConfig()
    cell = backend.make_backend(cfg)
    try:
        a = arm_limits_from_config(kinematics_from_config(cfg), cfg)
        b = arm_limits_from_specs(cell.arm.specs)
        assert a.joint_names == b.joint_names
        for f in ("lower_limits", "upper_limits", "velocity_limits", "acceleration_limits"):
            assert np.allclose(getattr(a, f), getattr(b, f)), f
        assert a.control_rate_hz == b.control_rate_hz
    finally:
        cell.close()


@pytest.mark.slow
def test_grasp_then_drop_stage_groups_and_a_miss() -> None:
    """The supervisor's split: GRASP_STAGES (verify after the lift), then DROP_STAGES. With the
    cube taken away before execution, verify reports the miss and nothing after the lift runs."""
    from cell.execution.run_plan import DROP_STAGES
    from cell.planning.grasp_motion import GraspPlan, plan_grasp
    from cell.types import Grasp

    cfg = CellConfig()
    kin = kinematics_from_config(cfg)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.025, 0.025, (3000, 3))
    ax = rng.integers(0, 3, 3000)
    pts[np.arange(3000), ax] = np.where(rng.uniform(size=3000) < 0.5, -0.025, 0.025)
    pts += (0.5, 0.0, 0.025)
    scene = scene_from_config(kin, cfg, pts)  # what the camera would have seen of the cube
    T = np.eye(4)
    T[:3, 0], T[:3, 1] = (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)
    T[:3, 2] = np.cross(T[:3, 0], T[:3, 1])
    T[:3, 3] = (0.5, 0.0, 0.03 + ROBOTIQ_2F85.tcp_offset)
    for with_cube in (True, False):
        cell = backend.make_backend(cfg)
        try:
            world = cell.world
            spec = objects.find_object(objects.list_objects("primitives"), "cube_50")
            obj = world.add_object(spec, (0.5, 0.0, 0.026)) if with_cube else None
            world.step(240)
            plan = plan_grasp(Grasp(T.copy(), 0.05), cell.arm.joint_positions(), scene, cfg)
            assert isinstance(plan, GraspPlan), str(plan)
            bodies = [obj.body_id] if obj is not None else []
            first = execute_grasp_plan(
                plan, cell, cfg, stages=GRASP_STAGES, contact=SimContactPolicy(cell.controls, lambda b=bodies: b)
            )
            if with_cube:
                assert first.completed and first.verify is not None and first.verify.holding, first.reason
                second = execute_grasp_plan(plan, cell, cfg, stages=DROP_STAGES)
                assert second.completed, second.reason
                assert set(second.trajectories) == {"transit", "home"}
                assert _in_bin(world, obj.body_id)
            else:
                assert not first.completed and first.failed_stage == "verify"
                assert "closed" in first.reason
                assert "transit" not in first.trajectories
        finally:
            cell.close()
