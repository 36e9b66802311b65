"""A UR5e cell (``robot.model = "ur5e"``): the planner and the simulator model the UR5e from Universal
Robots' published DH parameters (robots.description: the UR5 file's joints moved), the analytic IK
solves it, a UR driver configured for one arm while the planner plans another is refused before
anything connects, and the virtual UR5e cell clears a pile through the real backend. Before, the
planner always planned a UR5 (a UR5e at the same joints is 44-78 mm off) and a UR5e was refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from fakes import virtual_faults
from typer.testing import CliRunner

from cell.cli import app
from cell.config import load_config
from cell.errors import UserError
from cell.experiment.hardware.checks import check_config
from cell.planning.kinematics import Kinematics, kinematics_from_config
from robots import description as D
from robots.ur.kinematics import flange_poses, tcp_poses

REPO = Path(__file__).resolve().parents[1]
VIRTUAL = REPO / "examples" / "virtual_cell.toml"
UR5E = ['robot.model="ur5e"', 'hardware.ur.model="ur5e"']


@pytest.mark.parametrize("model", ["ur5", "ur5e"])
def test_the_planners_arm_is_the_published_dh_arm(model: str) -> None:
    m = pin.buildModelFromUrdf(str(D.arm_2f85_urdf(model)))
    d = m.createData()
    base, tool0 = m.getFrameId("base"), m.getFrameId("tool0")  # the controller's frames
    kin = Kinematics(model=model)
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = pin.neutral(m)
        q[:6] = rng.uniform(-3.0, 3.0, 6)
        pin.framesForwardKinematics(m, d, q)
        T = np.linalg.inv(d.oMf[base].homogeneous) @ d.oMf[tool0].homogeneous
        np.testing.assert_allclose(T, flange_poses(q[:6], model), atol=1e-9)
        # the planner's TCP (world = base_link, the controller's base turned half a turn)
        T_tcp = np.linalg.inv(d.oMf[base].homogeneous) @ kin.fk(q[:6])
        np.testing.assert_allclose(T_tcp, tcp_poses(q[:6], model, D.TCP_OFFSET_FROM_TOOL0), atol=1e-9)


def test_the_two_arms_differ_where_they_should() -> None:
    q = np.array([0.3, -1.2, 1.4, -1.7, -1.57, 0.2])
    a, b = Kinematics(model="ur5").fk(q), Kinematics(model="ur5e").fk(q)
    assert np.linalg.norm(a[:3, 3] - b[:3, 3]) > 0.04  # a UR5e planned as a UR5 lands cm off


def test_the_ur5e_is_solved_in_closed_form() -> None:
    kin = Kinematics(model="ur5e")
    assert kin._analytic is not None  # ur-analytic-ik's ur5e, mapped into the URDF's frames
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-2.5, 2.5, 6)
        T = kin.fk(q)
        sols = kin.ik(T, q + rng.normal(0.0, 0.05, 6))
        assert sols, q
        for s in sols:
            np.testing.assert_allclose(kin.fk(s), T, atol=1e-6)


def test_a_ur_driver_for_another_arm_than_the_planners_is_refused_before_connecting() -> None:
    cfg = load_config(REPO / "examples" / "ur_robotiq.toml", ['hardware.ur.model="ur5e"'])
    with pytest.raises(UserError, match=r"hardware.ur.model = 'ur5e' but robot.model = 'ur5'"):
        check_config(cfg, kinematics_from_config(cfg))
    confirmed = ['hardware.confirmed_defaults=["robot.home", "world.bin_center"]']  # the example's: to be measured
    ok = load_config(REPO / "examples" / "ur_robotiq.toml", UR5E + confirmed)
    assert kinematics_from_config(ok).arm_model == "ur5e"
    check_config(ok, kinematics_from_config(ok))  # the example's geometry holds for a UR5e too


@pytest.mark.slow
def test_the_virtual_ur5e_cell_clears_a_pile_through_the_real_backend(tmp_path: Path) -> None:
    out = tmp_path / "run"
    n = len(virtual_faults.CLOSED)
    argv = ["run", "--config", str(VIRTUAL), "--backend", "ur_robotiq", "--yes", "--scorer", "antipodal"]
    argv += ["--set", 'hardware.drivers="fakes.virtual_faults:recorded"', "--out", str(out), "--no-rerun"]
    for s in UR5E:
        argv += ["--set", s]
    res = CliRunner().invoke(app, [*argv, "--objects", "3", "--rounds", "1", "--seed", "1"])
    assert res.exit_code == 0, f"{res.output}\n{res.exception!r}"
    where = virtual_faults.CLOSED[n]
    assert len(where["in_bin"]) == 3 and not where["elsewhere"], where


def test_the_self_filter_gets_each_arms_own_geometry() -> None:
    """Its geometry cache was keyed by id(kin): a UR5e built where a freed UR5's model had been got
    the UR5's 19 boxes (a review's probe, on the 23rd model built). Models built in turn and freed,
    each body must have its own arm's boxes."""
    import gc

    from cell.planning.scene import _robot_geoms
    from cell.planning.self_filter import RobotBody

    q = np.array([0.0, -1.2, 1.4, -1.7, -1.57, 0.2])
    for i in range(30):
        kin = Kinematics(model="ur5e" if i % 3 == 2 else "ur5")
        assert len(RobotBody(kin, q, 0.0).centre) == len(_robot_geoms(kin)) + 1, i  # + the jaws' envelope
        del kin
        gc.collect()
