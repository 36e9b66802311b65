"""The composed UR5 + 2F-85 URDF: loads in PyBullet and pinocchio, TCP where documented."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pybullet as p
import pytest

from robots import description as D


@pytest.fixture(scope="module")
def urdf():
    return D.ur5_2f85_urdf()


def test_composed_urdf_is_cached_and_absolute(urdf) -> None:
    assert urdf.parent == D.cache_dir()
    assert D.ur5_2f85_urdf() == urdf
    root = ET.parse(urdf).getroot()
    meshes = [m.get("filename") for m in root.iter("mesh")]
    assert meshes and all(not m.startswith("package://") for m in meshes)
    assert all(__import__("pathlib").Path(m).is_file() for m in meshes)
    assert "drake" not in urdf.read_text()
    links = {lk.get("name"): lk for lk in root.findall("link")}
    for name in (D.BASE_LINK, D.FLANGE_LINK, D.TCP_LINK, D.LEFT_PAD_LINK, D.RIGHT_PAD_LINK):
        assert name in links
    assert links[D.LEFT_PAD_LINK].find("inertial") is not None


def test_pinocchio_loads_with_tcp_frame(urdf) -> None:
    model = pin.buildModelFromUrdf(str(urdf))
    names = [model.names[i] for i in range(1, model.njoints)]
    assert tuple(names[:6]) == D.ARM_JOINTS and D.GRIPPER_DRIVE_JOINT in names
    assert model.existFrame(D.TCP_LINK)
    bare = pin.buildModelFromUrdf(str(D.ur5_urdf()))
    assert bare.nq == 6
    np.testing.assert_allclose(bare.velocityLimit, D.ARM_VELOCITY_LIMITS)


def _pad_centres(c: int, body: int, angle: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    by_joint = {
        p.getJointInfo(body, i, physicsClientId=c)[1].decode(): i
        for i in range(p.getNumJoints(body, physicsClientId=c))
    }
    by_link = {
        p.getJointInfo(body, i, physicsClientId=c)[12].decode(): i
        for i in range(p.getNumJoints(body, physicsClientId=c))
    }
    p.resetJointState(body, by_joint[D.GRIPPER_DRIVE_JOINT], angle, physicsClientId=c)
    for name, mult in D.GRIPPER_MIMIC_JOINTS:
        p.resetJointState(body, by_joint[name], mult * angle, physicsClientId=c)

    def pose(link: str) -> tuple[np.ndarray, np.ndarray]:
        s = p.getLinkState(body, by_link[link], computeForwardKinematics=True, physicsClientId=c)
        return np.array(s[4]), np.array(p.getMatrixFromQuaternion(s[5])).reshape(3, 3)

    t0, R0 = pose(D.FLANGE_LINK)
    tcp, Rt = pose(D.TCP_LINK)
    L, _ = pose(D.LEFT_PAD_LINK)
    R, _ = pose(D.RIGHT_PAD_LINK)
    return R0.T @ (L - t0), R0.T @ (R - t0), R0.T @ (tcp - t0), R0.T @ Rt


def test_tcp_between_open_pads_with_documented_axes(urdf) -> None:
    c = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(urdf), useFixedBase=True, physicsClientId=c)
        left, right, tcp, R = _pad_centres(c, body, 0.0)
        np.testing.assert_allclose(tcp, (left + right) / 2, atol=5e-4)
        np.testing.assert_allclose(tcp, [0, 0, D.TCP_OFFSET_FROM_TOOL0], atol=1e-6)
        # x = approach = tool0 z, y = closing = line between the pads
        np.testing.assert_allclose(R[:, 0], [0, 0, 1], atol=1e-6)
        closing = (right - left) / np.linalg.norm(right - left)
        assert abs(abs(closing @ R[:, 1]) - 1) < 1e-3
        gap = np.linalg.norm(right - left) - D.PAD_SIZE[1]
        assert 0.084 < gap < 0.088  # 2F-85: 85 mm stroke
        left, right, _, _ = _pad_centres(c, body, D.GRIPPER_DRIVE_RANGE[1])
        assert np.linalg.norm(right - left) - D.PAD_SIZE[1] < 0.005
    finally:
        p.disconnect(c)


def test_pinocchio_and_pybullet_agree_on_tcp(urdf) -> None:
    q_arm = np.array([0.3, -1.2, 1.5, -1.9, -1.4, 0.7])
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    q = np.zeros(model.nq)
    q[:6] = q_arm
    pin.framesForwardKinematics(model, data, q)
    T_pin = data.oMf[model.getFrameId(D.TCP_LINK)].homogeneous
    c = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(urdf), useFixedBase=True, physicsClientId=c)
        info = [p.getJointInfo(body, i, physicsClientId=c) for i in range(p.getNumJoints(body, physicsClientId=c))]
        joints = {j[1].decode(): j[0] for j in info}
        links = {j[12].decode(): j[0] for j in info}
        for name, v in zip(D.ARM_JOINTS, q_arm, strict=True):
            p.resetJointState(body, joints[name], v, physicsClientId=c)
        s = p.getLinkState(body, links[D.TCP_LINK], computeForwardKinematics=True, physicsClientId=c)
        R = np.array(p.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        np.testing.assert_allclose(T_pin[:3, 3], s[4], atol=1e-6)
        np.testing.assert_allclose(T_pin[:3, :3], R, atol=1e-6)
    finally:
        p.disconnect(c)


def test_regenerated_when_a_source_changes(tmp_path) -> None:  # type: ignore[no-untyped-def]
    src = tmp_path / "ur5_robot.urdf"
    src.write_text(D.ur5_urdf().read_text())
    first = D.compose_urdf(src, D.robotiq_2f85_urdf(), tmp_path / "cache")
    stamp = first.stat().st_mtime_ns
    assert D.compose_urdf(src, D.robotiq_2f85_urdf(), tmp_path / "cache") == first
    assert first.stat().st_mtime_ns == stamp  # not rewritten
    src.write_text(src.read_text().replace('velocity="3.15"', 'velocity="3.0"', 1))
    second = D.compose_urdf(src, D.robotiq_2f85_urdf(), tmp_path / "cache")
    assert second != first and 'velocity="3.0"' in second.read_text()
