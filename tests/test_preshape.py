"""The pre-shape (``planning.preshape_clearance``): the jaws open for the approach only as wide as
the observed points between them need, plus a clearance on each side, and the plan, the executed
open and the row say so. Real planning scene, real PyBullet cell."""

from __future__ import annotations

import numpy as np
import pytest
from test_planning import top_down_grasp

from cell.config import CellConfig
from cell.execution.run_plan import execute_grasp_plan
from cell.experiment.sim.contact import SimContactPolicy
from cell.grasping.hand import ROBOTIQ_2F85
from cell.planning.grasp_motion import GraspPlan, plan_grasp, preshape_opening
from cell.planning.kinematics import Kinematics, kinematics_from_config
from cell.planning.scene import PlanningScene, scene_from_config
from robots.sim import backend, objects

H = ROBOTIQ_2F85


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return kinematics_from_config(CellConfig())


def _slab(center: tuple[float, float, float], size: tuple[float, float, float], n: int = 4000) -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.asarray(center) + rng.uniform(-0.5, 0.5, (n, 3)) * np.asarray(size)



def _scene(kin: Kinematics, points: np.ndarray) -> PlanningScene:
    return scene_from_config(kin, CellConfig(), points)


def test_the_opening_follows_the_farthest_point_between_the_jaws(kin: Kinematics) -> None:
    # a 4 mm wall (along world x) 10 mm off the grasp's centre plane: farthest point 12 mm out
    wall = _slab((0.51, 0.0, 0.03), (0.004, 0.06, 0.06))
    scene = _scene(kin, wall)
    g = top_down_grasp(0.5, 0.0, 0.04, width=H.max_width)
    res = scene.resolution
    opening = preshape_opening(scene, g, H, 0.015)
    assert opening is not None and abs(opening - 2 * (0.012 + 0.015)) <= 2 * res
    assert preshape_opening(scene, g, H, 0.0) is None  # off: fully open
    assert preshape_opening(scene, g, H, 0.04) is None  # wider than the stroke: fully open
    assert preshape_opening(_scene(kin, np.zeros((0, 3))), g, H, 0.015) is None  # nothing seen there


def test_points_outside_where_the_pads_sweep_do_not_widen_it(kin: Kinematics) -> None:
    wall = _slab((0.5, 0.0, 0.03), (0.004, 0.06, 0.06))
    g = top_down_grasp(0.5, 0.0, 0.04, width=H.max_width)
    base = preshape_opening(_scene(kin, wall), g, H, 0.015)
    # beside the pads across the closing axis (world y beyond the pads' width and a voxel), and
    # behind the hand bottom (above the palm face): neither is where the pads close
    beside = _slab((0.53, 0.05, 0.03), (0.004, 0.01, 0.06), 500)
    above = _slab((0.53, 0.0, 0.04 + H.tcp_offset + 0.03), (0.004, 0.01, 0.01), 500)
    assert preshape_opening(_scene(kin, np.vstack([wall, beside, above])), g, H, 0.015) == base
    # but a point where a pad sweeps does
    inside = _slab((0.52, 0.0, 0.03), (0.002, 0.01, 0.02), 200)
    wider = preshape_opening(_scene(kin, np.vstack([wall, inside])), g, H, 0.015)
    assert wider is not None and base is not None and wider > base + 0.03


def test_the_plan_opens_to_it_and_releases_fully(kin: Kinematics) -> None:
    cfg = CellConfig()
    box = _slab((0.5, 0.0, 0.02), (0.02, 0.05, 0.04))
    g = top_down_grasp(0.5, 0.0, 0.035, width=H.max_width)
    off = plan_grasp(g, np.asarray(cfg.robot.home), _scene(kin, box), cfg)
    assert isinstance(off, GraspPlan), str(off)
    assert off.opening is None and off.stage("open").gripper_width is None  # the default: fully open
    cfg.planning.preshape_clearance = 0.015
    on = plan_grasp(g, np.asarray(cfg.robot.home), _scene(kin, box), cfg)
    assert isinstance(on, GraspPlan), str(on)
    assert on.opening is not None and on.opening < 0.06
    assert on.stage("open").gripper_width == on.opening
    assert on.stage("release").gripper_width is None


@pytest.mark.slow
def test_the_gripper_opens_to_it_in_the_cell_and_still_picks() -> None:
    """A 25 mm wide box, pre-shaped with 15 mm on each side: the jaws open before the approach to
    what its plan says, less than the full stroke, hold the box and open fully at the release."""
    from cell.grasping.gpg import sample_grasps
    from cell.perception import process_frame

    cfg = CellConfig()
    cfg.planning.preshape_clearance = 0.015
    cell = backend.make_backend(cfg)
    try:
        world = cell.world
        spec = objects.find_object(objects.list_objects("primitives"), "box_25x25x100")
        obj = world.add_object(spec, (0.5, 0.0, 0.06))
        world.step(480)
        per = process_frame(cell.camera.capture(), cfg.perception)
        assert per.ok, per.reason
        grasps = sample_grasps(per.cloud, per.plane, H, cfg.sampling, np.random.default_rng(0))
        grasps = sorted(grasps, key=lambda gr: round(float(gr.approach[2]), 1))  # most vertical first
        scene = scene_from_config(kinematics_from_config(cfg), cfg, per.scene_cloud)
        plan = next(p for p in (plan_grasp(gr, cell.arm.joint_positions(), scene, cfg) for gr in grasps[:10])
                    if isinstance(p, GraspPlan))  # fmt: skip
        assert plan.opening is not None and plan.opening < H.max_width - 0.005
        res = execute_grasp_plan(plan, cell, cfg, contact=SimContactPolicy(cell.controls, lambda: [obj.body_id]))
        assert abs(res.results["open"].width - plan.opening) < 0.003  # opened to the pre-shape
        assert res.completed and res.verify is not None and res.verify.holding, res.reason
        assert res.results["release"].width > H.max_width - 0.005  # released fully
    finally:
        cell.close()


def test_resim_opens_as_the_run_opened() -> None:
    """``cell replay --resim`` runs the recorded stage names: "open" to the row's opening, the
    release fully (before, both fully: a pre-shaped approach re-simulated with wide jaws)."""
    from cell.experiment.sim.resim import _run_sequence

    cfg = CellConfig()
    cell = backend.make_backend(cfg)
    try:
        _run_sequence(cell, cfg, ["open"], {}, 0.05)
        assert abs(cell.gripper.width() - 0.05) < 0.002
        _run_sequence(cell, cfg, ["release"], {}, 0.05)
        assert cell.gripper.width() > H.max_width - 0.005
        cell.gripper.open(0.05)
        _run_sequence(cell, cfg, ["open"], {}, None)  # a row without an opening: fully open
        assert cell.gripper.width() > H.max_width - 0.005
    finally:
        cell.close()


def test_an_opening_past_this_grippers_stroke_opens_fully() -> None:
    """The hand model's stroke (86 mm) is wider than the sim gripper's calibrated one (85 mm): a
    pre-shape between them opens as far as the gripper goes instead of failing the attempt."""
    from cell.planning.grasp_motion import Stage

    cfg = CellConfig()
    cell = backend.make_backend(cfg)
    try:
        cell.gripper.open(0.04)
        over = (H.max_width + cell.gripper.specs.max_width) / 2
        plan = GraspPlan(top_down_grasp(0.5, 0.0, 0.04, width=H.max_width),
                         [Stage("open", "gripper", gripper_command="open", gripper_width=over)],
                         np.zeros(6), np.eye(4), None)  # fmt: skip
        res = execute_grasp_plan(plan, cell, None, stages=("open",), verify=False)
        assert res.completed and res.error is None, res.reason
        assert res.results["open"].width > cell.gripper.specs.max_width - 0.002
    finally:
        cell.close()
