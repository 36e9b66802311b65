"""Intel RealSense depth camera via pyrealsense2 (optional extra ``cell[realsense]``)."""

from robots.realsense.camera import RealSenseCamera
from robots.realsense.frames import camera_pose, depth_to_metres, intrinsics_of

__all__ = ["RealSenseCamera", "camera_pose", "depth_to_metres", "intrinsics_of"]
