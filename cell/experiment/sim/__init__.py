"""The simulated part of the experiment: scenes and resets in the PyBullet cell, the ground-truth
oracle, tidying, the floating hand's motion, re-simulation. The only place where the simulator and
the supervisor meet."""
