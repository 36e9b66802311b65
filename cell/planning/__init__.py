"""Motion planning of the cell: kinematics, planning scene, paths, timing, the grasp motion, verify."""
