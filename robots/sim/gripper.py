"""Simulated Robotiq 2F-85: one force-limited driver on ``finger_joint``, mimic joints geared to it.

Width is the gap between the pads' inner faces, as the gripper's own encoder would report it.
``object_detected`` is what the real gripper knows: the fingers stalled before reaching the
requested position. It never looks at simulator ground truth.
"""

from __future__ import annotations

import math

import numpy as np

from robots import description as D
from robots.errors import DeviceTimeoutError
from robots.hal import Gripper
from robots.settings import GripperConfig, SimConfig
from robots.sim.world import SimWorld
from robots.types import GripperResult, GripperSpecs

STALL_WINDOW_S = 0.05  # no progress towards the target over this long counts as a stall
STALL_EPS_RAD = 2e-4
AT_TARGET_RAD = 0.004


def stalled(progress: list[float], window: int, eps: float = STALL_EPS_RAD) -> bool:
    """True when the last ``window`` samples of ``progress`` (angle travelled towards the target)
    got no further than ``eps`` past the best before them, as a real gripper's stall detection:
    fingers jammed on an object may jitter or be pushed back (a blocked knuckle springs the finger
    back and forth by several mrad) without ever advancing, and that is a stall, not a timeout."""
    if len(progress) <= window:
        return False
    return max(progress[-window:]) - max(progress[:-window]) < eps


class SimGripper(Gripper):
    def __init__(self, world: SimWorld, cfg: GripperConfig, sim_cfg: SimConfig) -> None:
        self.world = world
        self.cfg = cfg
        self.torque_per_newton = float(sim_cfg.gripper_torque_per_newton)
        lo, hi = D.GRIPPER_DRIVE_RANGE
        # width(angle) from the kinematics, measured once on this world's robot
        angle0 = world.gripper_angle()
        self._angles = np.linspace(lo, hi, 33)
        widths = []
        for a in self._angles:
            world.set_gripper_angle(float(a))
            widths.append(world.jaw_width())
        world.set_gripper_angle(angle0)
        self._widths = np.array(widths)  # decreasing with angle
        self.closed_width = float(self._widths[-1])
        self.specs = GripperSpecs(
            min_width=0.0,
            max_width=min(0.085, float(self._widths[0])),
            max_force=235.0,
            max_speed=0.15,
            finger_width=D.PAD_SIZE[0],
        )
        self._m_per_rad = float((self._widths[0] - self._widths[-1]) / (hi - lo))
        self._torque = cfg.close_force * self.torque_per_newton
        self._command = (angle0, self._torque, 2.0)  # target rad, torque N m, max velocity rad/s
        world.add_state_hook(lambda: self._command, self._load)

    def _load(self, value: object) -> None:
        self._command = value  # type: ignore[assignment]
        self.world.drive_gripper(*self._command)

    def angle_for_width(self, width: float) -> float:
        w = float(np.clip(width, self._widths[-1], self._widths[0]))
        return float(np.interp(w, self._widths[::-1], self._angles[::-1]))

    def width(self) -> float:
        return self.world.jaw_width()

    def _move(self, target: float, speed: float, torque: float) -> float:
        """Drive towards ``target`` (rad) until there or stalled; returns the final angle."""
        w = self.world
        self._torque = torque
        self._command = (target, torque, speed / self._m_per_rad)
        w.drive_gripper(*self._command)
        window = max(2, round(STALL_WINDOW_S / w.time_step))
        travel = abs(target - w.gripper_angle()) * self._m_per_rad
        timeout = travel / speed * 3.0 + 1.0
        a = w.gripper_angle()
        sign = 1.0 if target >= a else -1.0
        progress = [sign * a]
        t0 = w.time
        while w.time - t0 < timeout:
            w.step(1)
            a = w.gripper_angle()
            progress.append(sign * a)
            if abs(a - target) < AT_TARGET_RAD:
                return a
            if stalled(progress, window):
                return a
        # only fingers that keep advancing without ever arriving get here (the sim's stand-in for
        # a gripper that never reports the end of a move)
        raise DeviceTimeoutError(f"gripper did not reach or stall within {timeout:.2f} s (angle {a:.3f} rad)")

    def _speed(self, speed: float | None) -> float:
        s = self.cfg.close_speed if speed is None else float(speed)
        if not (0 < s <= self.specs.max_speed) or math.isnan(s):
            raise ValueError(f"gripper speed {s} m/s outside (0, {self.specs.max_speed}]")
        return s

    def open(self, width: float | None = None, speed: float | None = None) -> GripperResult:
        target_w = self.specs.max_width if width is None else float(width)
        if not (self.specs.min_width <= target_w <= self.specs.max_width + 1e-9):
            raise ValueError(f"gripper width {target_w} m outside [0, {self.specs.max_width:.4f}]")
        target = self.angle_for_width(target_w)
        a = self._move(target, self._speed(speed), self.cfg.close_force * self.torque_per_newton)
        return GripperResult(width=self.width(), object_detected=abs(a - target) > 0.02)

    def close(self, speed: float | None = None, force: float | None = None) -> GripperResult:
        return self.move_to_angle(D.GRIPPER_DRIVE_RANGE[1], speed, force)

    def move_to_width(self, width: float, speed: float | None = None, force: float | None = None) -> GripperResult:
        """Drive the fingers towards a jaw opening (closing or opening) with the given force, as a
        gripper's position register does; ``object_detected``: stopped short of it."""
        return self.move_to_angle(self.angle_for_width(width), speed, force)

    def move_to_angle(self, target: float, speed: float | None = None, force: float | None = None) -> GripperResult:
        f = self.cfg.close_force if force is None else float(force)
        if not (0 < f <= self.specs.max_force) or math.isnan(f):
            raise ValueError(f"gripper force {f} N outside (0, {self.specs.max_force}]")
        closing = target >= self.world.gripper_angle()
        a = self._move(target, self._speed(speed), f * self.torque_per_newton)
        # stalled short of the target: the real gripper's "object detected" status
        return GripperResult(width=self.width(), object_detected=abs(target - a) > (0.03 if closing else 0.02))
