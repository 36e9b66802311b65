"""Small work functions for checking an executor end to end (used by tests and diagnostics)."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np


def seeded_value(seed: int, n: int = 1000) -> float:
    """A deterministic function of the seed: the mean of n draws."""
    return float(np.random.default_rng(seed).random(n).mean())


def die_once(marker_dir: str, key: str, seed: int) -> float:
    """Kill this worker process the first time it runs for ``key`` (SIGKILL: no cleanup)."""
    marker = Path(marker_dir) / f"{key}.started"
    if not marker.exists():
        marker.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return seeded_value(seed)


def fail(message: str) -> None:
    raise ValueError(message)
