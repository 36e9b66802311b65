"""The simulated cell's world and gripper (real PyBullet, DIRECT)."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from cell.config import CellConfig
from cell.planning.kinematics import Kinematics
from robots import description as D
from robots.errors import HardwareError
from robots.sim.backend import SimCell, make_backend
from robots.sim.objects import find_object, list_objects
from robots.sim.scripted import top_down_pose
from robots.sim.world import SimStateError
from robots.types import pos_quat_from_pose


def test_world_owns_its_client(cell: SimCell) -> None:
    cfg = CellConfig.model_validate({"extra_cameras": [{"name": "top", "eye": [0.5, 0, 0.9], "target": [0.5, 0, 0]}]})
    other = make_backend(cfg)
    try:
        assert other.world.client != cell.world.client
        assert p.isConnected(cell.world.client) and p.isConnected(other.world.client)
        top = other.extra_cameras["top"].capture()
        assert top.camera_name == "top" and top.depth[240, 320] == pytest.approx(0.9, abs=0.002)
    finally:
        other.close()
    assert p.isConnected(cell.world.client)
    with pytest.raises(HardwareError, match="unique"):
        make_backend(CellConfig.model_validate({"extra_cameras": [{"name": "main"}]}))


def test_layout_table_work_area_bin_reachable(cell: SimCell) -> None:
    w = cell.world
    lo, hi = p.getAABB(w.table_id, physicsClientId=w.client)
    assert abs(hi[2] - w.table_height) < 1e-6
    cx, cy = w.config.world.work_area_center
    half = w.config.world.work_area_size / 2
    assert lo[0] <= cx - half and hi[0] >= cx + half and lo[1] <= cy - half and hi[1] >= cy + half
    kin = Kinematics(T_world_base=w.T_world_base)
    seed = np.asarray(w.config.robot.home)
    above_bin = w.bin_pose[:3, 3] + [0, 0, 0.25]
    assert kin.ik(top_down_pose(above_bin), seed), "bin not reachable top-down"
    for dx in (-half, half):
        for dy in (-half, half):
            assert kin.ik(top_down_pose([cx + dx, cy + dy, 0.05]), seed), "work-area corner not reachable"


def test_snapshot_restore_exact_and_guarded(cell: SimCell) -> None:
    w = cell.world
    cube = find_object(list_objects("primitives"), "cube_50")
    o = w.add_object(cube, (0.5, 0.1, 0.1))
    try:
        sid = w.snapshot()
        q0 = cell.arm.joint_positions()
        before = w.object_pose(o.body_id)
        w.step(120)
        assert not np.allclose(w.object_pose(o.body_id), before)
        w.restore(sid)
        np.testing.assert_array_equal(w.object_pose(o.body_id), before)
        np.testing.assert_allclose(cell.arm.joint_positions(), q0, atol=1e-12)
        w.step(10)  # the arm holds where it was restored
        np.testing.assert_allclose(cell.arm.joint_positions(), q0, atol=2e-3)
    finally:
        w.remove_object(o.body_id)
    with pytest.raises(SimStateError, match="objects changed"):
        w.restore(sid)
    with pytest.raises(SimStateError, match="unknown snapshot"):
        w.restore(987654)


def test_gripper_stroke_and_empty_close(cell: SimCell) -> None:
    g = cell.gripper
    assert g.specs.max_width == pytest.approx(0.085, abs=1e-3)
    r = g.close()
    assert r.width < 0.004 and not r.object_detected
    r = g.open()
    assert r.width == pytest.approx(g.specs.max_width, abs=2e-3)
    r = g.open(width=0.04)
    assert r.width == pytest.approx(0.04, abs=2e-3)
    g.open()
    with pytest.raises(ValueError, match="width"):
        g.open(width=0.2)
    with pytest.raises(ValueError, match="force"):
        g.close(force=-1.0)


def test_fingers_symmetric_and_parallel_while_closing(cell: SimCell) -> None:
    w, g = cell.world, cell.gripper
    g.open()
    w.drive_gripper(D.GRIPPER_DRIVE_RANGE[1], 3.0, 0.1 / 0.106)
    worst_sym, worst_tilt = 0.0, 0.0
    for _ in range(200):
        w.step(1)
        T_tcp = w.link_pose(D.TCP_LINK)
        inv = np.linalg.inv(T_tcp)
        left = (inv @ np.append(w.pad_positions()[0], 1))[:3]
        right = (inv @ np.append(w.pad_positions()[1], 1))[:3]
        # mirror images across the TCP's x-z plane: same x, z and opposite y
        worst_sym = max(worst_sym, abs(left[1] + right[1]), abs(left[0] - right[0]), abs(left[2] - right[2]))
        for pad in (D.LEFT_PAD_LINK, D.RIGHT_PAD_LINK):
            R = inv[:3, :3] @ w.link_pose(pad)[:3, :3]
            # pad length axis (its z) stays along the approach (TCP x)
            worst_tilt = max(worst_tilt, float(np.arccos(np.clip(abs(R[0, 2]), -1, 1))))
    assert w.jaw_width() < 0.01  # it did close
    assert worst_sym < 1e-3
    assert worst_tilt < 0.05
    g.open()


def test_close_on_cube_detects_object(cell: SimCell) -> None:
    """The gripper reports an object only because the fingers stalled short of closed."""
    w = cell.world
    cube = find_object(list_objects("primitives"), "cube_50")
    tcp = w.link_pose(D.TCP_LINK)
    # hold a cube between the open pads (kinematic placement, gravity off for the check)
    p.setGravity(0, 0, 0, physicsClientId=w.client)
    # faces square to the closing axis; 12 mm deeper than the TCP so that the cube stays clear of the
    # inner knuckles, which reach about 24 mm behind the TCP (see docs/sim.md)
    o = w.add_object(cube, tcp[:3, 3] + 0.012 * tcp[:3, 0], pos_quat_from_pose(tcp)[1])
    try:
        r = cell.gripper.close()
        assert r.object_detected
        assert r.width == pytest.approx(0.05, abs=2e-3)
    finally:
        p.setGravity(0, 0, -9.81, physicsClientId=w.client)
        w.remove_object(o.body_id)
        cell.gripper.open()


@pytest.mark.parametrize("force", [20.0, 40.0])
def test_close_is_force_limited(cell: SimCell, force: float) -> None:
    """The pads squeeze with about the requested force (per jaw), not with the driver's maximum."""
    w = cell.world
    cube = find_object(list_objects("primitives"), "cube_50")
    tcp = w.link_pose(D.TCP_LINK)
    p.setGravity(0, 0, 0, physicsClientId=w.client)
    o = w.add_object(cube, tcp[:3, 3] + 0.012 * tcp[:3, 0], pos_quat_from_pose(tcp)[1])
    try:
        cell.gripper.close(force=force)
        cell.clock.sleep(0.2)
        for pad in w.pad_links:
            contacts = p.getContactPoints(bodyA=w.robot, bodyB=o.body_id, linkIndexA=pad, physicsClientId=w.client)
            normal = sum(cp[9] for cp in contacts)
            assert normal == pytest.approx(force, rel=0.3)
    finally:
        p.setGravity(0, 0, -9.81, physicsClientId=w.client)
        w.remove_object(o.body_id)
        cell.gripper.open()


def test_removing_a_support_wakes_what_rests_on_it(cell: SimCell) -> None:
    w = cell.world
    cube = find_object(list_objects("primitives"), "cube_50")
    low = w.add_object(cube, (0.5, 0.1, 0.025))
    high = w.add_object(cube, (0.5, 0.1, 0.076))
    try:
        w.step(720)  # 3 s: both at rest, asleep
        z0 = w.object_pose(high.body_id)[2, 3]
        assert z0 > 0.07
        w.remove_object(low.body_id)
        w.step(120)
        assert w.object_pose(high.body_id)[2, 3] < 0.03  # fell onto the table
    finally:
        w.clear_objects()


def test_stall_detection_sees_a_jammed_finger_that_jitters() -> None:
    """A finger jammed from the start (a knuckle on a mug wall) springs back and forth by ~8 mrad
    every ~17 steps without advancing: a stall, as a real 2F-85 reports it, not a timeout. The
    sawtooth is the shape measured in the sim (tests/test_sim_pick.py has the scene itself)."""
    from robots.sim.gripper import stalled

    window = 12
    tooth = list(np.linspace(-0.0083, 0.0, 17))
    jammed = tooth * 6
    assert any(stalled(jammed[:n], window) for n in range(window + 2, len(jammed) + 1))
    # the old rule (|a[-1] - a[-1 - window]| < eps) never fires on it
    assert not any(abs(jammed[n] - jammed[n - window]) < 2e-4 for n in range(window, len(jammed)))
    moving = list(np.arange(200) * 0.004)  # 0.1 m/s closing: about 4 mrad per 240 Hz step
    assert not any(stalled(moving[:n], window) for n in range(1, len(moving) + 1))
    at_rest = [0.3] * 20
    assert stalled(at_rest, window) and not stalled(at_rest[:window], window)
    pushed_back = list(0.3 - np.arange(20) * 0.001)
    assert stalled(pushed_back, window)
