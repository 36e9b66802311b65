"""Perception: depth frames -> world clouds, support plane, multi-view fusion."""

from cell.perception.backproject import crop_box, depth_to_camera_points, frame_to_world_points
from cell.perception.pipeline import PerceptionResult, fuse, process_frame, view_cloud

__all__ = [
    "PerceptionResult",
    "crop_box",
    "depth_to_camera_points",
    "frame_to_world_points",
    "fuse",
    "process_frame",
    "view_cloud",
]
