"""Is the RTDE data new? ur-rtde's receive interface keeps the last package it got: when its
thread or the link stalls, the joints, the TCP force and the modes read as they last were, and a
loop that trusts them streams on blind (a frozen force never trips the contact guard; frozen
joints look like perfect tracking while the arm stands still). The controller stamps every package
with its own clock (``getTimestamp``, s since it started), so the data is stale when that stamp
stops moving."""

from __future__ import annotations

import math

from robots.errors import SensorError


class RTDEFreshness:
    """Counts servo periods since the controller's timestamp last moved on. More than
    ``max_periods`` without a new package, a stamp that is not finite, or one that goes back (the
    controller restarted under the stream) is a ``SensorError``: no reading of it is evidence."""

    def __init__(self, host: str, max_periods: int) -> None:
        if max_periods < 1:
            raise ValueError(f"max_periods {max_periods} is not >= 1")
        self.host, self.max_periods = host, max_periods
        self.last: float | None = None
        self.unchanged = 0

    @classmethod
    def for_rate(cls, host: str, stale_s: float, dt: float) -> RTDEFreshness:
        # at least 3 periods: a client loop and a controller at the same rate can read one package twice
        return cls(host, max(3, math.ceil(stale_s / dt - 1e-9)))

    def observe(self, stamp: float, where: str) -> None:
        if not math.isfinite(stamp):
            raise SensorError(f"UR arm at {self.host}: the RTDE timestamp reads {stamp!r} {where}")
        if self.last is not None and stamp < self.last:
            raise SensorError(
                f"UR arm at {self.host}: the controller's clock went back from {self.last:.4f} to "
                f"{stamp:.4f} s {where} (the controller restarted?)"
            )
        if self.last is None or stamp > self.last:
            self.last, self.unchanged = stamp, 0
            return
        self.unchanged += 1
        if self.unchanged > self.max_periods:
            raise SensorError(
                f"UR arm at {self.host}: no new RTDE data for {self.unchanged} servo periods {where} "
                f"(the controller's timestamp stays at {stamp:.4f} s): joints and force are stale"
            )
