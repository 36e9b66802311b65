"""Local worker processes (the default; no Ray needed)."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from cell.executor.base import (
    Executor,
    ExecutorError,
    KeyCheck,
    ResultCallback,
    RetryCallback,
    UnitResult,
    WorkUnit,
    limit_threads,
    resolve,
)
from cell.executor.orphans import watch_parent
from cell.stop_request import raise_if_requested

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


@contextmanager
def _thread_env(threads: int) -> Iterator[None]:
    """Spawned children read these at start-up, before numpy/open3d size their thread pools
    (the initializer runs after numpy is imported: too late for OpenBLAS)."""
    saved = {v: os.environ.get(v) for v in _THREAD_VARS}
    os.environ.update(dict.fromkeys(_THREAD_VARS, str(threads)))
    try:
        yield
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


_STARTS: Any = None  # in a worker: the pool's queue of (unit key, pid) start reports


def _init_worker(threads: int, parent: int, starts: Any) -> None:
    global _STARTS
    limit_threads(threads)
    watch_parent(parent)
    _STARTS = starts


def _run_unit(key: str, fn: str, kwargs: dict[str, Any]) -> tuple[Any, str]:
    if _STARTS is not None:  # before the work: a unit that kills its worker is known by its pid
        _STARTS.put((key, os.getpid()))
    return resolve(fn)(**kwargs), f"pid{os.getpid()}"


@dataclass
class _Todo:
    """The units still to run: retried ones first, then fresh ones drawn lazily."""

    fresh: Iterator[WorkUnit]
    retry: deque[WorkUnit] = field(default_factory=deque)
    exhausted: bool = False

    def next(self) -> WorkUnit | None:
        if self.retry:
            return self.retry.popleft()
        u = None if self.exhausted else next(self.fresh, None)
        self.exhausted = u is None
        return u

    def empty(self) -> bool:
        return self.exhausted and not self.retry


@dataclass
class _Death:
    """A pool that broke: the units it lost (in the order they were submitted) and those charged
    with it (the ones the dead worker was running)."""

    lost: list[WorkUnit]
    charged: set[str]


class LocalExecutor(Executor):
    name = "local"

    def __init__(self, workers: int, threads_per_worker: int, max_retries: int = 2) -> None:
        self.workers = workers
        self.threads = threads_per_worker
        self.max_retries = max_retries

    def _pool(self, ctx: Any, starts: Any) -> ProcessPoolExecutor:
        # spawn: every worker starts clean (no inherited PyBullet client or torch thread pool)
        return ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(self.threads, os.getpid(), starts),
        )

    def run(
        self,
        units: Iterable[WorkUnit],
        *,
        on_result: ResultCallback | None = None,
        on_retry: RetryCallback | None = None,
    ) -> int:
        todo = _Todo(map(KeyCheck(), iter(units)))
        failures: dict[str, int] = {}  # deaths charged to each unit not yet done
        n_done = 0
        while not todo.empty():
            n, death = self._run_pool(todo, failures, on_result)
            n_done += n
            if death is not None:
                self._requeue(death, todo, failures, on_retry)
        return n_done

    def _run_pool(
        self, todo: _Todo, failures: dict[str, int], on_result: ResultCallback | None
    ) -> tuple[int, _Death | None]:
        """Run units on one pool until none are left or a worker dies (which breaks the pool)."""
        ctx = mp.get_context("spawn")
        starts = ctx.SimpleQueue()  # one per pool: a worker killed mid-put spoils only its own pool's
        pool = self._pool(ctx, starts)
        futures: dict[Future[tuple[Any, str]], WorkUnit] = {}
        running: dict[str, int] = {}  # unit key -> pid of the worker that began it
        window = 2 * self.workers  # units in flight: enough to keep every worker busy
        n_done, broken = 0, False
        try:
            while not broken:
                self._fill(pool, futures, todo, window)
                if not futures:
                    break
                finished, _ = wait(futures, return_when=FIRST_COMPLETED)
                _read_starts(starts, running)  # before the results: each finished unit's start is in
                for fut in finished:
                    if isinstance(fut.exception(), BrokenProcessPool):
                        broken = True  # kept in ``futures``: lost with the pool
                        continue
                    u = futures.pop(fut)
                    value, worker = _value(fut, u)
                    running.pop(u.key, None)
                    n_done += 1
                    if on_result:
                        on_result(UnitResult(u.key, value, failures.pop(u.key, 0) + 1, worker))
                # once every finished unit's result is in: a stop whose raise was dropped ends the run here
                raise_if_requested()
        except BaseException:
            # an interrupt (Ctrl-C, SIGTERM from a service manager) or a failed unit: the units in
            # flight are stopped, not waited for, since their results would not be kept (a
            # SIGTERM waited a minute for a long round, past docker's and K8s' grace periods)
            _stop_workers(pool)
            raise
        finally:
            procs = dict(getattr(pool, "_processes", None) or {})  # pid -> process, for its exit code
            pool.shutdown(wait=True, cancel_futures=True)
        _read_starts(starts, running)  # what the dead worker said before it died
        starts.close()
        if not broken:
            return n_done, None
        lost = list(futures.values())
        return n_done, _Death(lost, _charged(lost, running, procs))

    def _fill(self, pool: ProcessPoolExecutor, futures: dict[Future[Any], WorkUnit], todo: _Todo, window: int) -> None:
        with _thread_env(self.threads):  # spawn starts the workers during submit
            while len(futures) < window:
                u = todo.next()
                if u is None:
                    return
                futures[pool.submit(_run_unit, u.key, u.fn, u.kwargs)] = u

    def _requeue(self, death: _Death, todo: _Todo, failures: dict[str, int], on_retry: RetryCallback | None) -> None:
        """Charge the death to the units the dead worker ran; every lost unit runs again (those that
        never started, or ran in a worker the pool stopped, are not charged: they did not fail)."""
        for u in death.lost:
            if u.key not in death.charged:
                continue
            n = failures[u.key] = failures.get(u.key, 0) + 1
            if n > self.max_retries:
                raise ExecutorError(f"unit {u.key} lost its worker {n} times; giving up")
            if on_retry:
                on_retry(u.key, n, "worker process died")
        todo.retry.extend(death.lost)


def _value(fut: Future[tuple[Any, str]], u: WorkUnit) -> tuple[Any, str]:
    try:
        return fut.result()
    except Exception as exc:
        raise ExecutorError(f"unit {u.key} failed: {type(exc).__name__}: {exc}") from exc


def _read_starts(starts: Any, running: dict[str, int]) -> None:
    with contextlib.suppress(OSError, EOFError):  # a pipe a dead worker left torn: what was read stands
        while not starts.empty():
            key, pid = starts.get()
            running[key] = pid


def _charged(lost: list[WorkUnit], running: dict[str, int], procs: dict[int, Any]) -> set[str]:
    """The lost units whose worker died on its own (not stopped by the pool with SIGTERM once
    broken); if none can be told apart, every lost unit that had started, else every lost unit
    (a death is always charged to someone: a unit that keeps killing its worker must give up)."""
    started = {u.key: running[u.key] for u in lost if u.key in running}
    dead = {pid for pid, p in procs.items() if p.exitcode not in (None, 0, -signal.SIGTERM)}
    return {k for k, pid in started.items() if pid in dead} or set(started) or {u.key for u in lost}


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """SIGTERM every worker process of ``pool`` (the executor keeps them in a private dict)."""
    for proc in list(getattr(pool, "_processes", {}).values()):
        with contextlib.suppress(Exception):
            proc.terminate()
