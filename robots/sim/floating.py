"""The floating hand, a simulated device: the Robotiq 2F-85 alone, moved without the arm, as in the
VGN/GIGA simulation protocol, so that grasp detection can be compared apart from reachability and
motion planning (``cell run --hand floating``; the experiment layer moves it).

The hand is the gripper part of the composed URDF (same links, inertials and meshes as on the
arm), loaded as its own body into the backend's world and moved by a fixed constraint along
straight lines (teleported to the pre-grasp pose, as VGN does). Its gripper is the sim's own
``SimGripper`` driving this body, so closing force and width readings are those of the arm's
gripper. The UR5 is parked out of the way. Verify, labels and metrics are unchanged.
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pybullet as p

from robots import description as D
from robots.errors import HardwareError
from robots.hal import Arm
from robots.settings import CellSettings
from robots.sim.gripper_joints import GripperJoints
from robots.types import (
    ArmSpecs,
    ExecutionResult,
    FloatArray,
    JointTrajectory,
    SafetyState,
    pos_quat_from_pose,
    pose_from_pos_quat,
)

if TYPE_CHECKING:
    from robots.sim.backend import SimCell

PARK_Q = (np.pi, -1.2, 0.6, -1.57, -1.57, 0.0)  # the UR5 turned away from the work area
HAND_PARK = (0.0, 0.6, 0.8)  # m, where the floating hand waits (out of the camera's view of the area)
CONSTRAINT_FORCE = 500.0  # N: holds the hand against grip and contact forces
MOVE_SPEED = 0.1  # m/s along straight lines


def floating_hand_urdf() -> Path:
    """The gripper subtree (``robotiq_base_link`` down, with ``tcp``) of the composed URDF."""
    src = D.ur5_2f85_urdf()
    text = src.read_text()
    key = hashlib.sha256(text.encode()).hexdigest()[:16]
    out = D.cache_dir() / f"floating_2f85-{key}.urdf"
    if out.exists():
        return out
    root = ET.fromstring(text)
    children: dict[str, list[ET.Element]] = {}
    for j in root.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j)  # type: ignore[union-attr]
    keep_links, keep_joints, todo = {D.GRIPPER_BASE_LINK}, [], [D.GRIPPER_BASE_LINK]
    while todo:
        for j in children.get(todo.pop(), []):
            child = j.find("child").get("link")  # type: ignore[union-attr]
            keep_joints.append(j)
            keep_links.add(child)
            todo.append(child)
    robot = ET.Element("robot", {"name": "floating_2f85"})
    for link in root.findall("link"):
        if link.get("name") in keep_links:
            robot.append(link)
    for j in keep_joints:
        robot.append(j)
    from robots.fileio import write_text_atomic

    write_text_atomic(out, ET.tostring(robot, encoding="unicode"))
    return out


class FloatingHand:
    """The hand body, its mimic coupling and the constraint that moves it. Offers what
    ``SimGripper`` needs from a world (drive/read the finger joint, pad width, step, time)."""

    def __init__(self, world: Any) -> None:
        self.world = world
        self.client = c = world.client
        self.time_step = world.time_step
        self.body = p.loadURDF(
            str(floating_hand_urdf()), list(HAND_PARK), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c
        )
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {D.GRIPPER_BASE_LINK: -1}
        for i in range(p.getNumJoints(self.body, physicsClientId=c)):
            info = p.getJointInfo(self.body, i, physicsClientId=c)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
            p.setJointMotorControl2(self.body, i, p.VELOCITY_CONTROL, force=0.0, physicsClientId=c)
        # the same coupling, driver and pad settings as the gripper on the arm
        self.fingers = GripperJoints(c, self.body, self.joint_index, self.link_index)
        self.drive_joint = self.fingers.drive_joint
        self.fingers.couple()
        self.fingers.set_pad_friction(world.config.gripper.pad_friction)
        # TCP in the hand's base frame, to place the base for a wanted TCP pose
        T_w_base = self._base_pose()
        self.T_base_tcp = np.linalg.inv(T_w_base) @ self.link_pose(D.TCP_LINK)
        pos, quat = p.getBasePositionAndOrientation(self.body, physicsClientId=c)
        self.constraint = p.createConstraint(
            self.body,
            -1,
            -1,
            -1,
            p.JOINT_FIXED,
            [0, 0, 0],
            [0, 0, 0],
            pos,
            childFrameOrientation=quat,
            physicsClientId=c,
        )
        p.changeConstraint(self.constraint, maxForce=CONSTRAINT_FORCE, physicsClientId=c)
        self.set_gripper_angle(0.0)

    # --- what SimGripper uses ------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.world.time

    def step(self, n: int = 1) -> None:
        self.world.step(n)

    def add_state_hook(self, save: Any, load: Any) -> None:
        self.world.add_state_hook(save, load)

    def drive_gripper(self, target: float, torque: float, max_velocity: float) -> None:
        self.fingers.drive(target, torque, max_velocity)

    def gripper_angle(self) -> float:
        return self.fingers.angle()

    def set_gripper_angle(self, angle: float) -> None:
        self.fingers.set_angle(angle)

    def link_pose(self, link: str) -> np.ndarray:
        return self.fingers.link_pose(link)

    def jaw_width(self) -> float:
        return self.fingers.jaw_width()

    # --- moving the hand -----------------------------------------------------------------------
    def _base_pose(self) -> np.ndarray:
        pos, quat = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        return pose_from_pos_quat(pos, quat)

    def tcp_pose(self) -> np.ndarray:
        return self.link_pose(D.TCP_LINK)

    def _hold_base(self, T_w_base: np.ndarray) -> None:
        pos, quat = pos_quat_from_pose(T_w_base)
        p.changeConstraint(
            self.constraint,
            pos.tolist(),
            jointChildFrameOrientation=quat.tolist(),
            maxForce=CONSTRAINT_FORCE,
            physicsClientId=self.client,
        )

    def teleport_tcp(self, T_w_tcp: np.ndarray) -> None:
        T = np.asarray(T_w_tcp, float) @ np.linalg.inv(self.T_base_tcp)
        pos, quat = pos_quat_from_pose(T)
        p.resetBasePositionAndOrientation(self.body, pos.tolist(), quat.tolist(), physicsClientId=self.client)
        p.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        self._hold_base(T)

    def park(self) -> None:
        T = self.tcp_pose()
        T[:3, 3] = HAND_PARK
        self.teleport_tcp(T)

    def move_tcp(self, T_goal: np.ndarray, speed: float = MOVE_SPEED) -> float:
        """Straight line (same orientation as at the goal) to ``T_goal``; returns the TCP's final
        distance from it (large when something blocked the hand)."""
        from scipy.spatial.transform import Rotation, Slerp

        T0 = self.tcp_pose()
        T_goal = np.asarray(T_goal, float)
        dist = float(np.linalg.norm(T_goal[:3, 3] - T0[:3, 3]))
        n = max(2, int(np.ceil(dist / speed / self.time_step)))
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T_goal[:3, :3]])))
        for k in range(1, n + 1):
            s = k / n
            T = np.eye(4)
            T[:3, :3] = slerp(s).as_matrix()
            T[:3, 3] = (1 - s) * T0[:3, 3] + s * T_goal[:3, 3]
            self._hold_base(T @ np.linalg.inv(self.T_base_tcp))
            self.step(1)
        self.step(round(0.2 / self.time_step))
        return float(np.linalg.norm(self.tcp_pose()[:3, 3] - T_goal[:3, 3]))


class FloatingArm(Arm):
    """``hw.arm`` of a floating-hand cell: the parked UR5's joints, the hand's TCP. It never moves:
    the hand is moved by the experiment layer (``FloatingHand.move_tcp``), so ``execute`` refuses."""

    def __init__(self, parked: Arm, hand: FloatingHand) -> None:
        self.parked, self.hand = parked, hand
        self.specs: ArmSpecs = parked.specs

    def joint_positions(self) -> FloatArray:
        return self.parked.joint_positions()

    def joint_velocities(self) -> FloatArray:
        return self.parked.joint_velocities()

    def tcp_pose(self) -> FloatArray:
        return self.hand.tcp_pose()

    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        raise HardwareError("the floating hand has no arm to run a joint trajectory on")

    def stop(self) -> None:
        self.hand._hold_base(self.hand._base_pose())

    def safety_state(self) -> SafetyState:
        return self.parked.safety_state()


def make_floating(cell: SimCell, settings: CellSettings) -> tuple[SimCell, FloatingHand]:
    """The simulated cell with the arm parked and a floating hand as its gripper (and ``arm``)."""
    from dataclasses import replace

    from robots.sim.gripper import SimGripper

    cell.controls.move_to(np.asarray(PARK_Q, dtype=float))
    hand = FloatingHand(cell.world)
    gripper = SimGripper(hand, settings.gripper, settings.sim)  # type: ignore[arg-type]
    return replace(cell, arm=FloatingArm(cell.arm, hand), gripper=gripper), hand
