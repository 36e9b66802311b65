"""Local worker processes (the default; no Ray needed)."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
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


def _init_worker(threads: int, parent: int) -> None:
    limit_threads(threads)
    watch_parent(parent)


def _run_unit(fn: str, kwargs: dict[str, Any]) -> tuple[Any, str]:
    return resolve(fn)(**kwargs), f"pid{os.getpid()}"


class LocalExecutor(Executor):
    name = "local"

    def __init__(self, workers: int, threads_per_worker: int, max_retries: int = 2) -> None:
        self.workers = workers
        self.threads = threads_per_worker
        self.max_retries = max_retries

    def _pool(self) -> ProcessPoolExecutor:
        # spawn: every worker starts clean (no inherited PyBullet client or torch thread pool)
        return ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=mp.get_context("spawn"),
            initializer=_init_worker,
            initargs=(self.threads, os.getpid()),
        )

    def run(
        self,
        units: Iterable[WorkUnit],
        *,
        on_result: ResultCallback | None = None,
        on_retry: RetryCallback | None = None,
    ) -> int:
        fresh = map(KeyCheck(), iter(units))
        retry: deque[WorkUnit] = deque()
        attempts: dict[str, int] = {}
        window = 2 * self.workers  # units in flight: enough to keep every worker busy
        n_done = 0
        exhausted = False
        while not exhausted or retry:
            pool = self._pool()
            futures: dict[Future[tuple[Any, str]], WorkUnit] = {}
            try:
                while True:
                    with _thread_env(self.threads):  # spawn starts the workers during submit
                        while len(futures) < window and (retry or not exhausted):
                            u = retry.popleft() if retry else next(fresh, None)
                            if u is None:
                                exhausted = True
                                break
                            attempts[u.key] = attempts.get(u.key, 0) + 1
                            futures[pool.submit(_run_unit, u.fn, u.kwargs)] = u
                    if not futures:
                        break
                    finished, _ = wait(futures, return_when=FIRST_COMPLETED)
                    broken = False
                    for fut in finished:
                        u = futures.pop(fut)
                        try:
                            value, worker = fut.result()
                        except BrokenProcessPool:
                            broken = True
                            retry.append(u)
                            continue
                        except Exception as exc:
                            raise ExecutorError(f"unit {u.key} failed: {type(exc).__name__}: {exc}") from exc
                        n_done += 1
                        if on_result:
                            on_result(UnitResult(u.key, value, attempts[u.key], worker))
                        attempts.pop(u.key)
                    if broken:  # every unit still in flight went down with the pool
                        retry.extend(futures.values())
                        futures.clear()
                        break
            except BaseException:
                # an interrupt (Ctrl-C, SIGTERM from a service manager) or a failed unit: the units in
                # flight are stopped, not waited for, since their results would not be kept (a
                # SIGTERM waited a minute for a long round, past docker's and K8s' grace periods)
                _stop_workers(pool)
                raise
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
            for u in retry:
                if attempts[u.key] > self.max_retries:
                    raise ExecutorError(f"unit {u.key} lost its worker {attempts[u.key]} times; giving up")
                if on_retry:
                    on_retry(u.key, attempts[u.key], "worker process died")
        return n_done


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """SIGTERM every worker process of ``pool`` (the executor keeps them in a private dict)."""
    for proc in list(getattr(pool, "_processes", {}).values()):
        with contextlib.suppress(Exception):
            proc.terminate()
