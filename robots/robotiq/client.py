"""A blocking line-oriented client of the Robotiq URCap socket with per-reply timeouts.

A timeout or a dropped connection closes the socket (a late reply would otherwise be read as the
answer to the next request); the next request reconnects once before giving up.
"""

from __future__ import annotations

import socket
import threading
import time

from robots.errors import DeviceTimeoutError, HardwareError, NotConnectedError
from robots.robotiq import protocol


class RobotiqSocket:
    def __init__(self, host: str, port: int = 63352, *, timeout: float = 1.0) -> None:
        self.host, self.port, self.timeout = host, port, timeout
        self._sock: socket.socket | None = None
        self._buf = b""
        self._lock = threading.Lock()  # one request/reply in flight at a time

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def connect(self) -> None:
        self.close()
        try:
            self._sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
        except TimeoutError:
            raise DeviceTimeoutError(
                f"Robotiq gripper at {self.address}: no connection within {self.timeout} s"
            ) from None
        except OSError as exc:
            raise NotConnectedError(
                f"cannot connect to the Robotiq gripper at {self.address} ({exc.strerror or exc}); "
                "is the controller on and the Robotiq URCap installed?"
            ) from None
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._buf = b""

    def close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None
                self._buf = b""

    def set(self, **values: int) -> None:
        line = protocol.set_command(values)
        reply = self._request(line)
        if reply != protocol.ACK:
            raise HardwareError(f"Robotiq gripper at {self.address} refused {line.decode().strip()!r}: {reply!r}")

    def get(self, name: str) -> int:
        reply = self._request(protocol.get_command(name))
        try:
            return protocol.parse_get_reply(name, reply)
        except protocol.ProtocolError as exc:
            self.close()  # out of step with the server: start clean next time
            raise HardwareError(f"Robotiq gripper at {self.address}: {exc}") from None

    def _request(self, line: bytes) -> str:
        with self._lock:
            if self._sock is None:
                self.connect()
            assert self._sock is not None
            what = line.decode().strip()
            try:
                self._sock.sendall(line)
                return self._read_line(what)
            except TimeoutError:
                self.close()
                raise DeviceTimeoutError(
                    f"Robotiq gripper at {self.address} did not reply to {what!r} within {self.timeout} s"
                ) from None
            except OSError as exc:
                self.close()
                raise NotConnectedError(
                    f"connection to the Robotiq gripper at {self.address} dropped during {what!r} "
                    f"({exc.strerror or exc})"
                ) from None

    def _read_line(self, what: str) -> str:
        """One reply line within ``timeout`` in all: a server trickling bytes without a line end
        must not hold the caller for a timeout per byte."""
        assert self._sock is not None
        deadline = time.monotonic() + self.timeout
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0.0:
                raise TimeoutError
            self._sock.settimeout(left)
            chunk = self._sock.recv(1024)
            if not chunk:
                self.close()
                raise NotConnectedError(
                    f"connection to the Robotiq gripper at {self.address} dropped: the server closed it "
                    f"before answering {what!r}"
                )
            self._buf += chunk
            if len(self._buf) > 4096:
                self.close()
                raise HardwareError(f"Robotiq gripper at {self.address}: reply to {what!r} has no line end")
        self._sock.settimeout(self.timeout)
        raw, self._buf = self._buf.split(b"\n", 1)
        return raw.decode("ascii", errors="replace").strip()
