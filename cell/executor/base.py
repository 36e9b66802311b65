"""Executor interface, work units and the thread budget shared by both implementations."""

from __future__ import annotations

import abc
import importlib
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class ExecutorError(RuntimeError):
    """A unit failed for a reason other than its worker dying, or ran out of retries."""


@dataclass(frozen=True)
class WorkUnit:
    """One independent piece of work: ``fn`` ("module:function") called with ``kwargs``.

    ``key`` is derived from the unit's content (e.g. ``round-0007`` or a shard hash), never from
    the worker that runs it, so reruns and retries are recognised."""

    key: str
    fn: str
    kwargs: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class UnitResult:
    key: str
    value: Any
    attempts: int  # 1 when the first try succeeded
    worker: str  # pid or Ray node/worker id, for the run log only


RetryCallback = Callable[[str, int, str], None]  # (unit key, attempt that failed, reason)
ResultCallback = Callable[[UnitResult], None]


def derive_seed(run_seed: int, index: int) -> int:
    """The seed of unit ``index`` of a run: independent of executor and worker count."""
    return int(np.random.SeedSequence([int(run_seed), int(index)]).generate_state(1, dtype=np.uint32)[0])


def unit_keys(units: Sequence[WorkUnit]) -> list[str]:
    """The units' keys, refusing duplicates (a key names one result in the run folder)."""
    keys = [u.key for u in units]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})
        raise ExecutorError(f"work unit keys must be unique; repeated: {', '.join(dup[:5])}")
    return keys


def resolve(fn: str) -> Callable[..., Any]:
    module, _, name = fn.partition(":")
    if not module or not name:
        raise ExecutorError(f"work function {fn!r} is not of the form module:function")
    return getattr(importlib.import_module(module), name)


def limit_threads(threads: int) -> None:
    """Give this worker process its own small thread budget (no oversubscription)."""
    from cell.executor.threads import set_budget

    set_budget(threads)  # the stages' own thread counts are capped at it (cell.executor.threads)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(threads)
    try:
        import torch

        torch.set_num_threads(threads)
    except ImportError:  # torch is optional for some units
        pass


def thread_budget(workers: int, threads_per_worker: int | None, *, allow_oversubscribe: bool = False) -> int:
    cores = os.cpu_count() or 1
    if threads_per_worker is None:
        threads_per_worker = max(1, cores // max(1, workers))
    if not allow_oversubscribe and workers * threads_per_worker > cores:
        raise ExecutorError(
            f"{workers} workers x {threads_per_worker} threads exceeds {cores} cores; "
            "lower --workers or threads, or allow oversubscription explicitly"
        )
    return threads_per_worker


class Executor(abc.ABC):
    """Runs units; ``on_result`` is called as each unit finishes (in finish order)."""

    name: str = "?"

    @abc.abstractmethod
    def run(
        self,
        units: Iterable[WorkUnit],
        *,
        on_result: ResultCallback | None = None,
        on_retry: RetryCallback | None = None,
    ) -> int:
        """Run every unit exactly once to success, drawing them from ``units`` lazily (a bounded
        number in flight, so a huge run never sits in memory); returns how many ran."""

    def map(
        self,
        units: Sequence[WorkUnit],
        *,
        on_result: ResultCallback | None = None,
        on_retry: RetryCallback | None = None,
    ) -> list[UnitResult]:
        """``run``, keeping every result; returned in the order of ``units``."""
        keys = unit_keys(units)
        got: dict[str, UnitResult] = {}

        def keep(res: UnitResult) -> None:
            got[res.key] = res
            if on_result:
                on_result(res)

        self.run(units, on_result=keep, on_retry=on_retry)
        return [got[k] for k in keys]

    def close(self) -> None:  # noqa: B027 - optional hook
        pass

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class KeyCheck:
    """Refuses a unit key seen before (a key names one result in the run folder)."""

    def __init__(self) -> None:
        self.seen: set[str] = set()

    def __call__(self, u: WorkUnit) -> WorkUnit:
        if u.key in self.seen:
            raise ExecutorError(f"work unit keys must be unique; repeated: {u.key}")
        self.seen.add(u.key)
        return u
