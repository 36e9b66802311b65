"""A loopback stand-in for the Robotiq URCap socket server (port 63352 on a UR controller).

It speaks the same ASCII protocol (``SET VAR v ...`` -> ``ack``, ``GET VAR`` -> ``VAR v``) and
simulates the 2F-85's register behaviour over wall time: activation (STA 0 -> 1 -> 3), finger
travel at the commanded speed, object contact (OBJ 2 at ``object_at``), PRE echo, faults when
moved before activation. Failure injection: ``slow`` (delay a reply), ``drop_on`` (close the
connection instead of replying). Binds 127.0.0.1 only; every loop is bounded by a stop event.
"""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field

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


class FakeRobotiqServer:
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
        self.slow: dict[str, float] = {}  # command prefix -> reply delay (s)
        self.drop_on: str | None = None  # command prefix: close the connection instead of replying (once)
        self.log: list[tuple[float, str]] = []
        self.connections = 0
        self.state = FakeRobotiqState()
        if start_active:
            self.state.act, self.state.sta = 1, 3
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind(("127.0.0.1", 0))
        self._srv.listen(4)
        self._srv.settimeout(0.05)
        self.host, self.port = self._srv.getsockname()
        self._threads: list[threading.Thread] = []
        self._accept = threading.Thread(target=self._accept_loop, name="fake-robotiq-accept", daemon=True)

    # --- lifecycle ------------------------------------------------------------------------------
    def __enter__(self) -> FakeRobotiqServer:
        self._accept.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        self._stop.set()
        self._accept.join(timeout=2.0)
        for t in self._threads:
            t.join(timeout=2.0)
        self._srv.close()

    def commands(self) -> list[str]:
        with self._lock:
            return [c for _, c in self.log]

    # --- networking -----------------------------------------------------------------------------
    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            self.connections += 1
            t = threading.Thread(target=self._serve, args=(conn,), name="fake-robotiq-conn", daemon=True)
            self._threads.append(t)
            t.start()

    def _serve(self, conn: socket.socket) -> None:
        conn.settimeout(0.05)
        buf = b""
        with conn:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(1024)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                buf += chunk
                while b"\n" in buf:
                    raw, buf = buf.split(b"\n", 1)
                    line = raw.decode("ascii").strip()
                    with self._lock:
                        self.log.append((time.monotonic(), line))
                        drop = self.drop_on is not None and line.startswith(self.drop_on)
                        if drop:
                            self.drop_on = None
                    if drop:
                        return  # closes the connection without a reply
                    delay = next((d for p, d in self.slow.items() if line.startswith(p)), 0.0)
                    if delay and self._stop.wait(delay):
                        return
                    try:
                        conn.sendall((self._handle(line) + "\n").encode("ascii"))
                    except OSError:
                        return

    # --- register model -------------------------------------------------------------------------
    def _handle(self, line: str) -> str:
        parts = line.split()
        with self._lock:
            self._update(time.monotonic())
            if len(parts) >= 3 and parts[0] == "SET" and len(parts) % 2 == 1:
                pairs = list(zip(parts[1::2], parts[2::2], strict=True))
                for name, value in pairs:
                    self._set(name, int(value))
                return "ack"
            if len(parts) == 2 and parts[0] == "GET":
                return f"{parts[1]} {self._get(parts[1])}"
            return "?"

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
