"""VERIFY decides from robot-side signals only (issue #22): while it runs, every way of asking the
simulator where the objects are (their poses, boxes and contacts) raises, and VERIFY still gives
its verdict — the right one, from the jaw width and the gripper's own object detection."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from behaviours import verify
from cell.config import CellConfig
from cell.execution.run_plan import GRASP_STAGES, execute_grasp_plan
from cell.experiment.sim.contact import SimContactPolicy
from cell.grasping.hand import ROBOTIQ_2F85
from cell.planning.grasp_motion import GraspPlan, plan_grasp
from cell.planning.scene import scene_from_config
from cell.supervisor.context import Context
from cell.supervisor.records import GraspExecution
from cell.supervisor.stages import RealStages
from cell.supervisor.states import Outcome
from cell.types import Grasp
from robots.sim import backend, objects
from robots.sim.world import SimWorld


class TouchedTheTruth(AssertionError):
    pass


def _trap(*_: object, **__: object) -> object:
    raise TouchedTheTruth("VERIFY asked the simulator about the objects")


@pytest.fixture
def sealed(monkeypatch: pytest.MonkeyPatch):  # type: ignore[no-untyped-def]
    """While active, the simulator's object truth is off limits (joint states stay readable: the
    gripper's encoder is robot-side)."""

    def seal() -> None:
        for name in ("getAABB", "getBasePositionAndOrientation", "getContactPoints", "getClosestPoints"):
            monkeypatch.setattr(p, name, _trap)
        for name in ("aabb", "object_pose", "object_poses"):
            monkeypatch.setattr(SimWorld, name, _trap)

    return seal


def _cube_cloud() -> np.ndarray:
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.025, 0.025, (3000, 3))
    ax = rng.integers(0, 3, 3000)
    pts[np.arange(3000), ax] = np.where(rng.uniform(size=3000) < 0.5, -0.025, 0.025)
    return pts + (0.5, 0.0, 0.025)


@pytest.mark.slow
@pytest.mark.parametrize("cube_stays", [True, False])
def test_verify_uses_robot_side_signals_only(sealed, cube_stays: bool) -> None:  # type: ignore[no-untyped-def]
    cfg = CellConfig()
    cell = backend.make_backend(cfg)
    try:
        cube = cell.world.add_object(
            objects.find_object(objects.list_objects("primitives"), "cube_50"), (0.5, 0, 0.026)
        )
        cell.world.step(240)
        stages = RealStages(cfg, cell, scorer=object())
        T = np.eye(4)
        T[:3, 0], T[:3, 1] = (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)
        T[:3, 2] = np.cross(T[:3, 0], T[:3, 1])
        T[:3, 3] = (0.5, 0.0, 0.03 + ROBOTIQ_2F85.tcp_offset)
        plan = plan_grasp(
            Grasp(T, 0.05), cell.arm.joint_positions(), scene_from_config(stages.kin, cfg, _cube_cloud()), cfg
        )
        assert isinstance(plan, GraspPlan), str(plan)
        contact = SimContactPolicy(cell.controls, lambda: [cube.body_id])
        ex = execute_grasp_plan(plan, cell, cfg, stages=GRASP_STAGES, verify=False, contact=contact)
        assert ex.completed, ex.reason
        if not cube_stays:  # the cube slips away after the lift: the jaws close on nothing
            p.resetBasePositionAndOrientation(
                cube.body_id, (0.5, 0.3, 0.03), (0, 0, 0, 1), physicsClientId=cell.world.client
            )
            cell.world.step(240)
        ctx = Context(hw=cell, config=cfg, stages=stages, rng=np.random.default_rng(0))
        ctx.execution = GraspExecution(True, gripper=ex.gripper)
        sealed()
        outcome = verify.run(ctx)
        assert outcome is (Outcome.HOLDING if cube_stays else Outcome.MISSED), ctx.reason
    finally:
        cell.close()
