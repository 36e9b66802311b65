"""Grasp detection on a user's own cloud or depth image (``cell detect --cloud/--depth``,
``cell.detect_grasps``): inputs put in the world frame in metres, then the run's own stages."""
