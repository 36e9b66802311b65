"""Robotiq 2F-85 driver over the gripper URCap's ASCII socket (TCP port 63352 on the UR controller)."""

from robots.robotiq.calibration import RobotiqCalibration
from robots.robotiq.client import RobotiqSocket
from robots.robotiq.gripper import RobotiqGripper
from robots.robotiq.protocol import ObjectStatus

__all__ = ["ObjectStatus", "RobotiqCalibration", "RobotiqGripper", "RobotiqSocket"]
