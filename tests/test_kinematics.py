"""Kinematics: FK/IK round trips on the composed UR5 + 2F-85 model and the fallback UR5 model."""

from __future__ import annotations

import numpy as np
import pytest

from cell.config import CellConfig
from cell.planning.kinematics import Kinematics, _erd_share_dir, kinematics_from_config, pose_error


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics()


def _random_q(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-np.pi, np.pi, 6)


def test_ik_round_trip_random_poses(kin: Kinematics) -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = _random_q(rng)
        T = kin.fk(q)
        seed = q + rng.normal(0.0, 0.05, 6)
        sols = kin.ik(T, seed)
        assert sols, "a pose from FK must have IK"
        for s in sols:
            dp, da = pose_error(kin.fk(s), T)
            assert dp < 1e-4 and da < 1e-3
            assert kin.within_limits(s)
        # the generating configuration is among them, and nothing found is farther first
        assert any(np.allclose(s, q, atol=1e-3) for s in sols)
        d = [np.linalg.norm(s - seed) for s in sols]
        assert d == sorted(d)
        assert d[0] <= np.linalg.norm(q - seed) + 1e-6


def test_analytic_gives_several_solutions(kin: Kinematics) -> None:
    assert kin._analytic is not None, "ur-analytic-ik frames must match the URDF"
    q = np.array([0.3, -1.2, 1.4, -1.7, -1.5, 0.4])
    sols = kin.ik(kin.fk(q), q)
    assert len(sols) >= 4
    # the different branches are really different (elbow up/down, wrist flips)
    assert max(np.max(np.abs(s - sols[0])) for s in sols) > 0.5


def test_numeric_fallback_round_trip() -> None:
    k = Kinematics()
    k._analytic = None  # force damped least squares
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = _random_q(rng)
        T = k.fk(q)
        sols = k.ik(T, q + rng.normal(0.0, 0.2, 6))
        assert sols
        dp, da = pose_error(k.fk(sols[0]), T)
        assert dp < 1e-4 and da < 1e-3


def test_fallback_model_matches_composed_tcp(kin: Kinematics) -> None:
    """example-robot-data UR5 + fixed TCP offset gives the same TCP as the composed URDF."""
    urdf = _erd_share_dir() / "example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
    fb = Kinematics(urdf=urdf, package_dirs=[str(_erd_share_dir())], tcp_frame="tool0")
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = _random_q(rng)
        dp, da = pose_error(fb.fk(q), kin.fk(q))
        assert dp < 1e-6 and da < 1e-6


def test_tcp_axes_follow_flange(kin: Kinematics) -> None:
    """TCP x (approach) is tool0's z, out of the flange; the TCP lies 0.13 m along it."""
    q = np.array([0.1, -1.5, 1.5, -1.6, -1.57, 0.2])
    T_tcp = kin.fk(q)
    T_tool0 = kin.frame_pose(q, "tool0")
    assert np.allclose(T_tcp[:3, 0], T_tool0[:3, 2], atol=1e-9)
    d = T_tcp[:3, 3] - T_tool0[:3, 3]
    assert np.allclose(d / np.linalg.norm(d), T_tool0[:3, 2], atol=1e-6)
    assert 0.1 < np.linalg.norm(d) < 0.2


def test_base_pose_from_config() -> None:
    cfg = CellConfig()
    cfg.robot.base_position = (0.2, -0.1, 0.05)
    cfg.robot.base_yaw = np.pi / 2
    k = kinematics_from_config(cfg)
    k0 = Kinematics()
    q = np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0])
    p0 = k0.fk(q)[:3, 3]
    p = k.fk(q)[:3, 3]
    assert np.allclose(p, [0.2 - p0[1], -0.1 + p0[0], 0.05 + p0[2]], atol=1e-9)
    sols = k.ik(k.fk(q), q)
    assert np.allclose(sols[0], q, atol=1e-6)


def test_unreachable_pose_has_no_solution(kin: Kinematics) -> None:
    T = np.eye(4)
    T[:3, 3] = [2.0, 0.0, 0.5]
    assert kin.ik(T, np.zeros(6)) == []
    assert "reach" in kin.reachable_hint(T)


def test_solutions_respect_narrow_limits() -> None:
    k = Kinematics()
    k.lower = np.full(6, -np.pi / 2)
    k.upper = np.full(6, np.pi / 2)
    q = np.array([0.3, -1.2, 1.0, -0.7, -1.2, 0.4])
    sols = k.ik(k.fk(q), q)
    assert sols and all(k.within_limits(s) for s in sols)


def test_tcp_closing_axis_joins_the_pads() -> None:
    """TCP y (closing) is the line between the two pads; the TCP origin lies between them."""
    k = Kinematics()
    if not k.composed:
        pytest.skip("needs the composed UR5 + 2F-85 URDF")
    q = np.array([0.1, -1.5, 1.5, -1.6, -1.57, 0.2])
    T_tcp = k.fk(q)
    pl = k.frame_pose(q, "left_inner_finger_pad")[:3, 3]
    pr = k.frame_pose(q, "right_inner_finger_pad")[:3, 3]
    d = (pr - pl) / np.linalg.norm(pr - pl)
    assert abs(abs(d @ T_tcp[:3, 1]) - 1.0) < 1e-3
    assert np.linalg.norm((pl + pr) / 2 - T_tcp[:3, 3]) < 2e-3
