"""Threads inside one process: the budget an executor gives its workers, and the pools that the
decision path's stages run their parts on.

A worker of ``cell run --workers N`` gets ``cores / N`` threads (``limit_threads``); a stage that
asks its config for more (``scoring.threads``, ``sampling.threads``) is capped at that budget,
since two workers each spinning two threads on two cores made scoring 2.9x slower (pile, 4 rounds,
seed 100: score median 164 -> 468 ms per attempt). Outside a worker the budget is the machine's
cores. The stages' results never depend on their thread count, so the cap changes no row.
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor

from cell.errors import UserError

BUDGET_VAR = "CELL_THREADS"


def set_budget(threads: int) -> None:
    """This process (and the children it spawns) may keep ``threads`` threads busy."""
    if threads < 1:
        raise ValueError(f"a thread budget is at least 1, got {threads}")
    os.environ[BUDGET_VAR] = str(int(threads))


def budget() -> int:
    """Threads this process may keep busy: its executor's budget, else the machine's cores."""
    raw = os.environ.get(BUDGET_VAR)
    if raw is not None:
        try:
            value = int(raw)
        except ValueError:
            raise UserError(f"environment variable {BUDGET_VAR}={raw!r} is not a whole number of threads") from None
        if value < 1:
            raise UserError(f"environment variable {BUDGET_VAR}={raw!r}: a thread budget is at least 1")
        return value
    return os.cpu_count() or 1


def capped(requested: int) -> int:
    """``requested`` threads, at most the process's budget, at least one."""
    return max(1, min(int(requested), budget()))


@functools.lru_cache(maxsize=8)
def pool(threads: int, name: str) -> ThreadPoolExecutor:
    """A process-wide pool of ``threads`` for the stage ``name`` (it runs on every decision)."""
    return ThreadPoolExecutor(max_workers=threads, thread_name_prefix=name)


os.register_at_fork(after_in_child=pool.cache_clear)  # a forked child has none of the parent's threads
