"""Map between the 2F-85's position/speed/force registers (0-255) and SI units.

The position register is linear in the jaw opening to within a millimetre; the end counts vary
per gripper, so they come from config or from ``RobotiqGripper.calibrate()``.
"""

from __future__ import annotations

from dataclasses import dataclass

from robots.settings.hardware import RobotiqConfig


@dataclass(frozen=True)
class RobotiqCalibration:
    open_count: int = 0
    closed_count: int = 227
    open_width: float = 0.085
    closed_width: float = 0.0
    min_speed: float = 0.02
    max_speed: float = 0.15
    min_force: float = 20.0
    max_force: float = 235.0

    @classmethod
    def from_config(cls, cfg: RobotiqConfig) -> RobotiqCalibration:
        return cls(
            open_count=cfg.open_count,
            closed_count=cfg.closed_count,
            open_width=cfg.open_width,
            closed_width=cfg.closed_width,
            min_speed=cfg.min_speed,
            max_speed=cfg.max_speed,
            min_force=cfg.min_force,
            max_force=cfg.max_force,
        )

    def width(self, count: int) -> float:
        """Jaw opening (m) of a position count; counts beyond the calibrated ends are clamped."""
        c = min(max(count, self.open_count), self.closed_count)
        frac = (c - self.open_count) / (self.closed_count - self.open_count)
        return self.open_width + frac * (self.closed_width - self.open_width)

    def count(self, width: float) -> int:
        """Position count for a jaw opening (m); raises ValueError outside the calibrated stroke."""
        lo, hi = self.closed_width, self.open_width
        if not lo - 1e-6 <= width <= hi + 1e-6:
            raise ValueError(f"width {width:.4f} m is outside the gripper's stroke [{lo:.4f}, {hi:.4f}] m")
        frac = (hi - width) / (hi - lo)
        return round(self.open_count + frac * (self.closed_count - self.open_count))

    def speed_count(self, speed: float) -> int:
        return _to_count(speed, self.min_speed, self.max_speed, "speed", "m/s")

    def force_count(self, force: float) -> int:
        return _to_count(force, self.min_force, self.max_force, "force", "N")


def _to_count(value: float, lo: float, hi: float, what: str, unit: str) -> int:
    if not value > 0:
        raise ValueError(f"gripper {what} {value!r} {unit} must be positive")
    # below the gripper's minimum it still moves at its minimum: clamp, not refuse
    v = min(max(value, lo), hi)
    if value > hi * (1 + 1e-6):
        raise ValueError(f"gripper {what} {value} {unit} exceeds the maximum {hi} {unit}")
    return round(255 * (v - lo) / (hi - lo))
