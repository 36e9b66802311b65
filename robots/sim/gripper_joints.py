"""The Robotiq 2F-85's joints in one PyBullet body: the mimic coupling, the finger driver and the
pad readings. Shared by the arm's body (``SimWorld``) and the floating hand, so both grip alike."""

from __future__ import annotations

import numpy as np
import pybullet as p

from robots import description as D
from robots.types import FloatArray, pose_from_pos_quat

GRIPPER_DRIVER_TORQUE = 3.0  # N m on finger_joint: field notes, about 55-60 N grip


def link_pose(client: int, body: int, index: int) -> FloatArray:
    """World pose of link ``index`` of ``body`` (-1: its base)."""
    if index < 0:
        pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=client)
    else:
        s = p.getLinkState(body, index, computeForwardKinematics=True, physicsClientId=client)
        pos, quat = s[4], s[5]
    return pose_from_pos_quat(pos, quat)


class GripperJoints:
    """``finger_joint`` and its mimic joints in ``body``; ``joint_index`` / ``link_index`` map the
    body's joint and link names to PyBullet indices (the base link at -1)."""

    def __init__(self, client: int, body: int, joint_index: dict[str, int], link_index: dict[str, int]) -> None:
        self.client = client
        self.body = body
        self.joint_index = joint_index
        self.link_index = link_index
        self.drive_joint = joint_index[D.GRIPPER_DRIVE_JOINT]
        self.pad_links = (link_index[D.LEFT_PAD_LINK], link_index[D.RIGHT_PAD_LINK])

    def couple(self) -> list[int]:
        """Gear each mimic joint to ``finger_joint`` (PyBullet ignores <mimic>); returns the
        constraint ids. Field notes: gearRatio = -multiplier, erp 1.0, and the mimic joints'
        default motors off (the caller's job) keep the pads parallel."""
        ids = []
        for name, mult in D.GRIPPER_MIMIC_JOINTS:
            cid = p.createConstraint(
                self.body,
                self.drive_joint,
                self.body,
                self.joint_index[name],
                p.JOINT_GEAR,
                [1, 0, 0],
                [0, 0, 0],
                [0, 0, 0],
                physicsClientId=self.client,
            )
            p.changeConstraint(cid, gearRatio=-mult, maxForce=10000, erp=1.0, physicsClientId=self.client)
            ids.append(cid)
        return ids

    def set_pad_friction(self, lateral: float) -> None:
        """Pad contact settings that held every test object (field notes)."""
        for link in self.pad_links:
            p.changeDynamics(
                self.body,
                link,
                lateralFriction=float(lateral),
                spinningFriction=0.005,
                rollingFriction=0.0,
                frictionAnchor=True,
                physicsClientId=self.client,
            )

    def drive(self, target: float, torque: float, max_velocity: float) -> None:
        p.setJointMotorControl2(
            self.body,
            self.drive_joint,
            p.POSITION_CONTROL,
            targetPosition=float(target),
            force=float(torque),
            maxVelocity=float(max_velocity),
            positionGain=1.0,
            velocityGain=1.0,
            physicsClientId=self.client,
        )

    def angle(self) -> float:
        return float(p.getJointState(self.body, self.drive_joint, physicsClientId=self.client)[0])

    def set_angle(self, angle: float) -> None:
        """Teleport the fingers to ``finger_joint`` = angle (mimic joints follow) and hold."""
        p.resetJointState(self.body, self.drive_joint, angle, 0.0, physicsClientId=self.client)
        for name, mult in D.GRIPPER_MIMIC_JOINTS:
            p.resetJointState(self.body, self.joint_index[name], mult * angle, 0.0, physicsClientId=self.client)
        self.drive(angle, GRIPPER_DRIVER_TORQUE, 2.0)

    def link_pose(self, link: str) -> FloatArray:
        return link_pose(self.client, self.body, self.link_index[link])

    def pad_positions(self) -> tuple[FloatArray, FloatArray]:
        return self.link_pose(D.LEFT_PAD_LINK)[:3, 3], self.link_pose(D.RIGHT_PAD_LINK)[:3, 3]

    def jaw_width(self) -> float:
        """Gap between the pads' inner faces (what the gripper's encoder reports)."""
        left, right = self.pad_positions()
        return max(0.0, float(np.linalg.norm(right - left)) - D.PAD_SIZE[1])
