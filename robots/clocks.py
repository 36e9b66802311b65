"""Clocks of the HAL that need no simulator: wall time (hardware) and a manual clock (time passes only
when told: dry runs and tests)."""

from __future__ import annotations

import time

from robots.hal import Clock


class ManualClock(Clock):
    """Time advances only through ``sleep``/``advance``: deterministic, for dry runs and tests."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def sleep(self, seconds: float) -> None:
        if seconds < 0:
            raise ValueError(f"cannot sleep a negative time ({seconds} s)")
        self._t += float(seconds)

    advance = sleep


class WallClock(Clock):
    """Monotonic wall time: the hardware runs in real time, so sleeping is just waiting."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)
