"""Geometry of the parallel hand in the paper's grasp frame.

Frame: x = approach, y = closing direction, z = x cross y; origin at the bottom centre of the
hand, i.e. on the palm face midway between the finger roots. The fingers extend from x = 0 to
x = finger_length; the closing area is the box between the inner pad faces:
0 <= x <= finger_length, |y| <= width / 2, |z| <= finger_width / 2.
The palm occupies -palm_depth <= x < 0. The TCP (the point the arm servoes) sits on the x axis
at ``tcp_offset`` (between the fingertip pads).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class HandGeometry:
    max_width: float = 0.085  # m, jaw opening at full stroke (Robotiq 2F-85)
    min_width: float = 0.0
    finger_thickness: float = 0.00635  # along y, one pad
    finger_width: float = 0.022  # along z, pad width
    finger_length: float = 0.0375  # along x, from the hand bottom to the fingertips ("hand depth")
    palm_depth: float = 0.06  # along x behind the origin (the gripper body)
    palm_width: float = 0.15  # along y, outer size of the body
    palm_height: float = 0.075  # along z
    tcp_offset: float = 0.0175  # along x from the origin to the TCP (pad centre)

    @property
    def outer_width(self) -> float:
        """Width across both fingers at full opening (what must fit between obstacles)."""
        return self.max_width + 2.0 * self.finger_thickness


ROBOTIQ_2F85 = HandGeometry()
