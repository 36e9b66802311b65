"""Small work functions for checking an executor end to end (used by tests and diagnostics)."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np


def seeded_value(seed: int, n: int = 1000) -> float:
    """A deterministic function of the seed: the mean of n draws."""
    return float(np.random.default_rng(seed).random(n).mean())


def unit_value(run_seed: int, index: int, n: int = 1000) -> float:
    """Like a real unit: derives its own seed from the run seed and its index, in the worker."""
    from cell.executor.base import derive_seed

    return seeded_value(derive_seed(run_seed, index), n)


_LEAK = np.random.default_rng()  # unseeded: fresh entropy in every worker process


def leaky_value(run_seed: int, index: int) -> float:
    """A unit that depends on its worker (a process-wide, unseeded RNG, as a sampler that forgot its
    seed): what the worker-count test must catch. A seeded process-wide RNG would leak too, but
    only where the units are split unevenly, and a loaded pool may hand all of them to one worker."""
    return float(_LEAK.random()) + seeded_value(run_seed + index, 10)


def die_once(marker_dir: str, key: str, seed: int) -> float:
    """Kill this worker process the first time it runs for ``key`` (SIGKILL: no cleanup)."""
    marker = Path(marker_dir) / f"{key}.started"
    if not marker.exists():
        marker.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return seeded_value(seed)


DIE_ONCE_ENV = "CELL_TEST_DIE_ONCE"  # "<marker dir>|<unit key>": that unit kills its worker once


def die_if_asked(key: str) -> None:
    """Test hook called by the workloads' unit functions: SIGKILL this worker the first time the
    unit named in ``$CELL_TEST_DIE_ONCE`` runs (spawned workers inherit the variable)."""
    spec = os.environ.get(DIE_ONCE_ENV)
    if not spec:
        return
    marker_dir, _, target = spec.partition("|")
    if key != target:
        return
    marker = Path(marker_dir) / f"{key.replace('/', '_')}.started"
    if not marker.exists():
        marker.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)


def fail(message: str) -> None:
    raise ValueError(message)


def sleep_then_mark(seconds: float, marker: str) -> float:
    """A long unit: sleep, then leave a marker file (it ran to its end)."""
    import time

    time.sleep(seconds)
    Path(marker).write_text("done")
    return seconds


def _count_start(marker_dir: str, key: str) -> int:
    """Leave one marker per time ``key`` starts; returns how many times it started before."""
    d = Path(marker_dir)
    n = len(list(d.glob(f"{key}.start*")))
    (d / f"{key}.start{n}").write_text(str(os.getpid()))
    return n


def die_times(marker_dir: str, key: str, times: int, seed: int) -> float:
    """Kill this worker the first ``times`` runs of ``key`` (an OOM-prone round), after a moment
    (the other units have started meanwhile)."""
    import time

    if _count_start(marker_dir, key) < times:
        time.sleep(0.3)
        os.kill(os.getpid(), signal.SIGKILL)
    return seeded_value(seed)


def counted_sleep(marker_dir: str, key: str, seconds: float) -> float:
    """A unit that notes each time it starts, then sleeps (whether it was charged for a death it
    did not cause is then checked against how often it really ran)."""
    import time

    _count_start(marker_dir, key)
    time.sleep(seconds)
    return seconds
