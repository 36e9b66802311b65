"""cell: a PointNetGPD grasping cell orchestrator (UR5 + Robotiq 2F-85)."""

__version__ = "0.1.0"
