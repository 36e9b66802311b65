"""Hardware abstraction layer of the cell, its backends and robot/gripper descriptions."""
