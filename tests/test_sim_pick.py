"""Scripted picks in the simulated cell: IK above the object, descend, close, lift 10 cm.

IK is ``cell.planning.kinematics.Kinematics`` (pinocchio model of the composed URDF)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from cell.config import CellConfig
from cell.planning.kinematics import Kinematics
from robots import description as D
from robots.sim.backend import SimCell, make_backend
from robots.sim.objects import ObjectSpec, find_object, list_objects
from robots.sim.scripted import joint_move, top_down_pick, top_down_pose


def _pick(
    cell: SimCell,
    kin: Kinematics,
    spec: ObjectSpec,
    xy: tuple[float, float],
    grasp_offset: np.ndarray,
    tcp_z: float,
    yaw: float,
) -> None:
    w = cell.world
    w.clear_objects()
    cell.arm.clear_allowed_contacts()
    cell.arm.move_to(np.asarray(w.config.robot.home))
    lo_z = 0.06
    obj = w.add_object(spec, (xy[0], xy[1], lo_z))
    w.step(240)  # settle on the table
    T0 = w.object_pose(obj.body_id)
    g = T0[:3, :3] @ grasp_offset + T0[:3, 3]
    out = top_down_pick(cell, kin, top_down_pose([g[0], g[1], tcp_z], yaw), lift=0.10, object_ids=(obj.body_id,))
    T1 = w.object_pose(obj.body_id)
    assert out.close.object_detected, "gripper closed without stalling on the object"
    assert all(m.completed and m.max_tracking_error < 0.02 for m in out.moves)
    assert T1[2, 3] - T0[2, 3] > 0.09, f"object rose only {T1[2, 3] - T0[2, 3]:.3f} m"
    # still between the fingers: both pads touch it, and it sits between them along the closing axis
    pads = {w.link_index[D.LEFT_PAD_LINK], w.link_index[D.RIGHT_PAD_LINK]}
    touching = {cp[3] for cp in p.getContactPoints(bodyA=w.robot, bodyB=obj.body_id, physicsClientId=w.client)}
    assert pads <= touching, f"pads touching the object: {touching & pads}"
    T_tcp = w.link_pose(D.TCP_LINK)
    grasp_pt = (np.linalg.inv(T_tcp) @ np.append(T1[:3, :3] @ grasp_offset + T1[:3, 3], 1))[:3]
    assert abs(grasp_pt[1]) < 0.01 and out.after_lift.width > 0.005


def test_pick_cube(cell: SimCell, kin: Kinematics) -> None:
    cube = find_object(list_objects("primitives"), "cube_50")
    _pick(cell, kin, cube, (0.5, -0.05), np.zeros(3), tcp_z=0.035, yaw=0.0)
    assert cell.gripper.width() == pytest.approx(0.05, abs=3e-3)
    # a snapshot taken while holding restores a hold: the devices' commands come back with it
    w = cell.world
    body = w.objects[0].body_id
    held = w.object_pose(body)
    sid = w.snapshot()
    cell.gripper.open()
    cell.clock.sleep(0.5)
    assert w.object_pose(body)[2, 3] < held[2, 3] - 0.05  # dropped
    w.restore(sid)
    cell.clock.sleep(1.0)
    np.testing.assert_allclose(w.object_pose(body)[:3, 3], held[:3, 3], atol=2e-3)
    # carry it over the bin and let go: it lands inside the bin's walls
    arm = cell.arm
    q_bin = kin.ik(top_down_pose(w.bin_pose[:3, 3] + [0, 0, 0.25]), arm.joint_positions())[0]
    arm.execute(joint_move(arm.joint_positions(), q_bin, arm.specs))
    cell.gripper.open()
    cell.clock.sleep(1.0)
    pos = w.object_pose(body)[:3, 3]
    geo = w.config.world
    inner = geo.bin_size[0] / 2 - geo.bin_wall
    assert np.all(np.abs(pos[:2] - w.bin_pose[:2, 3]) < inner) and pos[2] < geo.bin_size[2]


def test_pick_cylinder(cell: SimCell, kin: Kinematics) -> None:
    cyl = find_object(list_objects("primitives"), "cylinder_60x80")
    _pick(cell, kin, cyl, (0.45, 0.08), np.zeros(3), tcp_z=0.06, yaw=0.7)


@pytest.mark.ycb
def test_pick_ycb_mug_by_handle(cell: SimCell, kin: Kinematics, ycb_path: Path) -> None:
    mug = find_object(list_objects("ycb", ycb_path), "mug")
    # the handle is a vertical loop 45-68 mm along the mug's +x, 14 mm thick (measured on the mesh);
    # pinch it from above with the closing axis across its thickness (world y)
    _pick(cell, kin, mug, (0.52, 0.0), np.array([0.062, -0.002, 0.0]), tcp_z=0.065, yaw=np.pi / 2)


@pytest.mark.ycb
def test_close_blocked_from_the_start_reports_a_stall(ycb_path: Path) -> None:
    """The right inner knuckle lands on the mug's wall beside the handle: the fingers cannot move
    at all. A real 2F-85 reports a stall (object detected) at the open width; the sim used to raise
    DeviceTimeoutError here ("did not reach or stall within 3.54 s")."""
    from cell.execution.verify import classify_width

    cfg = CellConfig()
    cfg.sim.object_collision = "urdf"  # the packaged pieces: the wall where the knuckle lands, as measured
    cell = make_backend(cfg)
    try:
        w = cell.world
        kin = Kinematics(T_world_base=w.T_world_base)
        mug = find_object(list_objects("ycb", ycb_path), "mug")
        obj = w.add_object(mug, (0.52, 0.0, 0.06))
        w.step(240)
        T0 = w.object_pose(obj.body_id)
        g = T0[:3, :3] @ np.array([0.045, -0.01, 0.0]) + T0[:3, 3]
        out = top_down_pick(cell, kin, top_down_pose([g[0], g[1], 0.05], np.pi / 2), object_ids=(obj.body_id,))
        assert out.close.object_detected
        # it is the blocked case: the jaws stayed at (about) the open width
        assert out.close.width > cell.gripper.specs.max_width - 0.003
        # the command keeps driving (as on the real gripper): lifted off the wall, the fingers close
        # on nothing, and a robot-side verify calls it a miss rather than a hardware fault
        why = classify_width(
            out.after_lift.width, cell.gripper.specs.min_width, cell.gripper.specs.max_width, cfg.planning
        )
        assert why is not None and "closed" in why
    finally:
        cell.close()
