"""Universal Robots arm over RTDE (ur-rtde, optional extra ``cell[ur]``)."""

from robots.ur.arm import URArm, world_T_base
from robots.ur.checks import JOINT_NAMES, prepare_stream, ur_specs
from robots.ur.rtde_loader import MissingDriverError, import_rtde

__all__ = ["JOINT_NAMES", "MissingDriverError", "URArm", "import_rtde", "prepare_stream", "ur_specs", "world_T_base"]
