"""A loopback stand-in for the Robotiq URCap socket server (port 63352 on a UR controller).

The socket and the protocol are ``robots.virtual.urcap.URCapServer``'s; this model
simulates the 2F-85's register behaviour over wall time: activation (STA 0 -> 1 -> 3), finger
travel at the commanded speed, object contact (OBJ 2 at ``object_at``), PRE echo, faults when
moved before activation. Failure injection: ``slow`` (delay a reply), ``drop_on`` (close the
connection instead of replying), from the server. Binds 127.0.0.1 only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from robots.virtual.urcap import URCapServer

PHYSICAL_CLOSED = 227  # counts where the empty 2F-85 stops when asked for 255
COUNTS_PER_M = PHYSICAL_CLOSED / 0.085


@dataclass
class _Motion:
    start_pos: float
    target: int
    t0: float
    speed: float  # counts/s


@dataclass
class FakeRobotiqState:
    act: int = 0
    gto: int = 0
    atr: int = 0
    adr: int = 0
    pos_request: int = 0
    spe: int = 255
    force: int = 150
    sta: int = 0
    flt: int = 0
    pos: float = 0.0
    activation_start: float | None = None
    motion: _Motion | None = None
    extra: dict[str, int] = field(default_factory=dict)


class FakeRobotiqServer(URCapServer):
    """The URCap socket (``robots.virtual.urcap``) over the wall-time register model below."""

    def __init__(
        self,
        *,
        object_at: int | None = None,
        time_scale: float = 10.0,
        activation_time: float = 0.3,
        start_active: bool = False,
    ) -> None:
        self.object_at = object_at  # count at which closing fingers meet an object
        self.time_scale = time_scale  # > 1 runs the gripper faster than real (short tests)
        self.activation_time = activation_time
        self.state = FakeRobotiqState()
        if start_active:
            self.state.act, self.state.sta = 1, 3
        super().__init__(self)

    def __enter__(self) -> FakeRobotiqServer:
        self.start()
        return self

    def update(self) -> None:
        self._update(time.monotonic())

    def set(self, name: str, value: int) -> None:
        self._set(name, value)

    def get(self, name: str) -> int:
        return self._get(name)

    # --- register model -------------------------------------------------------------------------
    def _set(self, name: str, v: int) -> None:
        s, now = self.state, time.monotonic()
        if name == "ACT":
            if v == 0:
                s.act, s.sta, s.gto, s.flt, s.motion, s.activation_start = 0, 0, 0, 0, None, None
            elif s.act == 0:
                s.act, s.sta, s.activation_start = 1, 1, now
        elif name == "GTO":
            s.gto = v
            if v == 1:
                if s.sta != 3:
                    s.flt = 7  # the activation bit must be set prior to an action
                    return
                speed_mps = 0.02 + (0.15 - 0.02) * s.spe / 255
                s.motion = _Motion(s.pos, s.pos_request, now, speed_mps * COUNTS_PER_M * self.time_scale)
        elif name == "POS":
            s.pos_request = v
        elif name == "SPE":
            s.spe = v
        elif name == "FOR":
            s.force = v
        elif name == "ATR":
            s.atr = v
        elif name == "ADR":
            s.adr = v

    def _get(self, name: str) -> int:
        s = self.state
        return {
            "ACT": s.act,
            "GTO": s.gto,
            "ATR": s.atr,
            "ADR": s.adr,
            "SPE": s.spe,
            "FOR": s.force,
            "STA": s.sta,
            "FLT": s.flt,
            "PRE": s.pos_request if s.gto else 0,
            "POS": round(s.pos),
            "OBJ": self._obj(),
        }.get(name, 0)

    def _stop_count(self, m: _Motion) -> float:
        target = min(m.target, PHYSICAL_CLOSED)
        if self.object_at is not None and m.start_pos < self.object_at <= target:
            return float(self.object_at)
        return float(target)

    def _update(self, now: float) -> None:
        s = self.state
        if s.sta == 1 and s.activation_start is not None and now - s.activation_start >= self.activation_time:
            s.sta = 3
        m = s.motion
        if m is None:
            return
        goal = self._stop_count(m)
        travelled = m.speed * (now - m.t0)
        s.pos = min(goal, m.start_pos + travelled) if goal >= m.start_pos else max(goal, m.start_pos - travelled)

    def _obj(self) -> int:
        s, m = self.state, self.state.motion
        if m is None:
            return 3 if s.sta == 3 else 0
        goal = self._stop_count(m)
        if abs(s.pos - goal) > 1e-9:
            return 0
        if goal < min(m.target, PHYSICAL_CLOSED):
            return 2  # stopped on an object while closing
        return 3
