"""Workers that do not outlive the process that started them.

A local worker watches its parent: when the parent is gone (killed, crashed) the worker exits at
once instead of blocking forever on a dead pipe (each holds a simulator and torch, ~650 MB)."""

from __future__ import annotations

import os
import threading
import time

POLL_S = 0.5


def watch_parent(parent: int, poll_s: float = POLL_S) -> threading.Thread:
    """In a worker: a daemon thread that ends the process when ``parent`` is no longer its parent."""

    def run() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:  # reparented: the parent died
                os._exit(3)

    t = threading.Thread(target=run, name="parent-watch", daemon=True)
    t.start()
    return t
