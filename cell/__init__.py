"""cell: a PointNetGPD grasping cell orchestrator (UR5 + Robotiq 2F-85)."""

from cell.detection.api import detect_grasps

__all__ = ["__version__", "detect_grasps"]
__version__ = "0.1.0"
