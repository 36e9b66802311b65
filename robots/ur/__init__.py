"""Universal Robots arm over RTDE (ur-rtde, optional extra ``cell[ur]``)."""

from robots.ur.arm import JOINT_NAMES, URArm, world_T_base
from robots.ur.rtde_loader import MissingDriverError, import_rtde

__all__ = ["JOINT_NAMES", "MissingDriverError", "URArm", "import_rtde", "world_T_base"]
