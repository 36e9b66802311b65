"""A loopback server of the Robotiq URCap socket protocol (port 63352 on a UR controller).

It speaks the ASCII protocol of ``robots.robotiq.protocol`` (``SET VAR v ...`` -> ``ack``,
``GET VAR`` -> ``VAR v``) over 127.0.0.1 and leaves what the registers do to a model: the test
fake's wall-time register model (tests/fakes/robotiq_server.py) or the virtual cell's simulated
2F-85 (``robots.virtual.gripper``). Failure injection: ``slow`` (delay a reply), ``drop_on`` (close
the connection instead of replying, once). Every loop is bounded by a stop event.
"""

from __future__ import annotations

import socket
import threading
import time
from typing import Protocol


class RegisterModel(Protocol):
    def set(self, name: str, value: int) -> None:
        """One register of a ``SET`` line (in the line's order)."""

    def get(self, name: str) -> int: ...

    def update(self) -> None:
        """Bring the registers up to now (called before every request)."""


class URCapServer:
    def __init__(self, model: RegisterModel) -> None:
        self.model = model
        self.slow: dict[str, float] = {}  # command prefix -> reply delay (s)
        self.drop_on: str | None = None  # command prefix: close the connection instead of replying (once)
        self.log: list[tuple[float, str]] = []
        self.connections = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind(("127.0.0.1", 0))
        self._srv.listen(4)
        self._srv.settimeout(0.05)
        self.host, self.port = self._srv.getsockname()
        self._threads: list[threading.Thread] = []
        self._accept = threading.Thread(target=self._accept_loop, name="urcap-accept", daemon=True)
        self._started = False

    # --- lifecycle ------------------------------------------------------------------------------
    def start(self) -> URCapServer:
        if not self._started:
            self._started = True
            self._accept.start()
        return self

    def __enter__(self) -> URCapServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        self._stop.set()
        if self._started:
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
            t = threading.Thread(target=self._serve, args=(conn,), name="urcap-conn", daemon=True)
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
                    if not self._answer(conn, raw.decode("ascii").strip()):
                        return

    def _answer(self, conn: socket.socket, line: str) -> bool:
        """Reply to one request; False when the connection is to end."""
        with self._lock:
            self.log.append((time.monotonic(), line))
            drop = self.drop_on is not None and line.startswith(self.drop_on)
            if drop:
                self.drop_on = None
        if drop:
            return False  # closes the connection without a reply
        delay = next((d for p, d in self.slow.items() if line.startswith(p)), 0.0)
        if delay and self._stop.wait(delay):
            return False
        try:
            conn.sendall((self.handle(line) + "\n").encode("ascii"))
        except OSError:
            return False
        return True

    def handle(self, line: str) -> str:
        parts = line.split()
        with self._lock:
            self.model.update()
            if len(parts) >= 3 and parts[0] == "SET" and len(parts) % 2 == 1:
                try:
                    pairs = [(name, int(value)) for name, value in zip(parts[1::2], parts[2::2], strict=True)]
                except ValueError:
                    return "?"
                for name, value in pairs:
                    self.model.set(name, value)
                return "ack"
            if len(parts) == 2 and parts[0] == "GET":
                return f"{parts[1]} {self.model.get(parts[1])}"
            return "?"
