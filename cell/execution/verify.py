"""Is the object held after the lift? Only what a real robot knows: the jaw width against
"closed on nothing" and "still open", the gripper's own object-detected flag, and the width
again after a hold (a slipping or falling object changes it). Never the simulator's truth."""

from __future__ import annotations

import math
from dataclasses import dataclass

from robots.errors import SensorError
from robots.types import GripperResult


@dataclass(frozen=True)
class VerifyResult:
    holding: bool
    reason: str
    width: float  # m, right after the lift
    width_after_hold: float | None  # m, after ``hold_time``
    object_detected: bool | None  # the gripper's flag from the close command

    def as_dict(self) -> dict[str, object]:
        return {
            "holding": self.holding,
            "reason": self.reason,
            "width": self.width,
            "width_after_hold": self.width_after_hold,
            "object_detected": self.object_detected,
        }


def classify_width(
    width: float, min_width: float, open_width: float, cfg: object, detected: bool | None = None
) -> str | None:
    """Why this width means 'not holding', or None when it is between closed and open. Near the open
    end, a close the gripper says stopped on an object (``detected``) is an object as wide as the
    stroke, not a close that never happened (a foam brick held at 82.7 mm of 85 was let go)."""
    closed_margin = float(cfg.verify_closed_margin)  # type: ignore[attr-defined]
    open_margin = float(cfg.verify_open_margin)  # type: ignore[attr-defined]
    # a width that is not a number says nothing: it must fail the check (a NaN compares False both ways)
    if not math.isfinite(width):
        return f"jaw width {width} is not finite: the gripper's reading cannot be trusted"
    if width <= min_width + closed_margin:
        return f"jaws closed to {width * 1000:.1f} mm: nothing between the fingers"
    if width >= open_width - open_margin and detected is not True:
        return f"jaws still open at {width * 1000:.1f} mm: the gripper did not close"
    return None


def _width(gripper: object, when: str) -> float:
    """The jaw width; a reading that is not a number says neither held nor lost: a SensorError
    (the round stops), not a miss retried with a gripper that cannot be read."""
    w = float(gripper.width())  # type: ignore[attr-defined]
    if not math.isfinite(w):
        raise SensorError(f"the gripper's jaw width reads {w} {when}")
    return w


def verify_hold(gripper: object, clock: object, close_result: GripperResult | None, cfg: object) -> VerifyResult:
    """Check the grasp now, hold ``verify_hold_time`` on ``clock`` and check the width again.

    ``gripper`` is a ``robots.hal.Gripper`` (its specs give the closed and open widths), ``clock``
    a ``robots.hal.Clock``, ``cfg`` a ``PlanningConfig``."""
    specs = gripper.specs  # type: ignore[attr-defined]
    w0 = _width(gripper, "after the lift")
    detected = None if close_result is None else bool(close_result.object_detected)
    why = classify_width(w0, specs.min_width, specs.max_width, cfg, detected)
    if why is not None:
        return VerifyResult(False, why, w0, None, detected)
    if detected is False:
        return VerifyResult(False, "the gripper reports no object", w0, None, detected)
    hold = float(cfg.verify_hold_time)  # type: ignore[attr-defined]
    if hold > 0:
        clock.sleep(hold)  # type: ignore[attr-defined]
    w1 = _width(gripper, f"after a {hold:.1f} s hold")
    why = classify_width(w1, specs.min_width, specs.max_width, cfg, detected)
    if why is not None:
        return VerifyResult(False, f"after a {hold:.1f} s hold: {why}", w0, w1, detected)
    slip = abs(w1 - w0)
    if slip > float(cfg.verify_slip_tolerance):  # type: ignore[attr-defined]
        return VerifyResult(
            False, f"width changed {slip * 1000:.1f} mm during a {hold:.1f} s hold: slipping", w0, w1, detected
        )
    return VerifyResult(True, f"holding at {w1 * 1000:.1f} mm", w0, w1, detected)
