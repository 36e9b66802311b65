"""Two watchdogs, so that the arm stops when this process stops commanding it.

- Controller side: ``setWatchdog(min_hz)`` makes the UR's control script stop when no kick arrives
  for ``1 / min_hz`` s (covers a dead process or a lost network). While idle this thread kicks it;
  while a trajectory streams only the control loop kicks it, so a stalled loop is caught too.
- Client side: while streaming, this thread calls ``servoStop`` itself when the control loop has
  not completed a period for ``timeout`` s (a stall inside this process, e.g. a blocked call).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any


class ServoWatchdog:
    def __init__(
        self,
        control: Any,
        *,
        timeout: float,
        robot_min_hz: float,
        stop: Callable[[], None],
        lock: threading.Lock,
    ) -> None:
        self.control, self.timeout, self.stop_arm, self.lock = control, timeout, stop, lock
        self.idle_kick_period = 0.5 / robot_min_hz  # twice the controller's minimum rate
        self.tripped = False
        self.stall_s = 0.0
        self._streaming = False
        self._last = time.monotonic()
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ur-watchdog", daemon=True)
        self._thread.start()

    def start_stream(self) -> None:
        self.tripped, self.stall_s = False, 0.0
        self._last = time.monotonic()
        self._streaming = True

    def kick(self) -> None:
        self._last = time.monotonic()

    def end_stream(self) -> None:
        self._streaming = False

    def close(self) -> None:
        self._closed.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        poll = min(self.timeout / 4, self.idle_kick_period)
        last_idle_kick = 0.0
        while not self._closed.wait(poll):
            now = time.monotonic()
            if self._streaming:
                gap = now - self._last
                if not (gap <= self.timeout) and not self.tripped:  # a NaN timeout trips at once
                    self.tripped, self.stall_s = True, gap
                    # no lock: the loop that holds it is the one that stalled
                    self.stop_arm()
            elif now - last_idle_kick >= self.idle_kick_period and self.lock.acquire(blocking=False):
                try:
                    self.control.kickWatchdog()
                    last_idle_kick = now
                except Exception:  # a dropped connection shows up in the next command
                    pass
                finally:
                    self.lock.release()
