"""The UR driver's nominal DH kinematics against the UR5 URDF (pinocchio), and the world frame."""

from __future__ import annotations

import numpy as np
import pytest

from robots.settings.devices import RobotConfig
from robots.ur import world_T_base
from robots.ur.kinematics import flange_poses, tcp_poses


def test_dh_matches_the_ur5_urdf() -> None:
    pin = pytest.importorskip("pinocchio")
    from robots.description import ur5_urdf

    model = pin.buildModelFromUrdf(str(ur5_urdf()))
    data = model.createData()
    base, tool0 = model.getFrameId("base"), model.getFrameId("tool0")
    rng = np.random.default_rng(3)
    qs = rng.uniform(-np.pi, np.pi, (20, 6))
    F = flange_poses(qs, "ur5")
    for q, T in zip(qs, F, strict=True):
        pin.framesForwardKinematics(model, data, q)
        ref = data.oMf[base].actInv(data.oMf[tool0]).homogeneous
        np.testing.assert_allclose(T, ref, atol=1e-9)


def test_world_frame_puts_home_tcp_in_front_of_the_robot() -> None:
    # the controller's base frame is the URDF base_link turned by pi: at home the TCP is at
    # negative x in base, positive x in the world (over the sim's work area at x = 0.5)
    home = np.array(RobotConfig().home)
    p_base = tcp_poses(home, "ur5")[:3, 3]
    p_world = (world_T_base(RobotConfig()) @ tcp_poses(home, "ur5"))[:3, 3]
    assert p_base[0] < -0.25 and p_world[0] > 0.25
    np.testing.assert_allclose(p_world[:2], -p_base[:2], atol=1e-12)


def test_tcp_axes_follow_the_project_convention() -> None:
    F = flange_poses(np.zeros(6), "ur5e")
    T = tcp_poses(np.zeros(6), "ur5e", tcp_offset=0.15)
    np.testing.assert_allclose(T[:3, 0], F[:3, 2], atol=1e-12)  # approach = flange z
    np.testing.assert_allclose(T[:3, 1], F[:3, 0], atol=1e-12)  # closing = flange x
    np.testing.assert_allclose(T[:3, 3], F[:3, 3] + 0.15 * F[:3, 2], atol=1e-12)
