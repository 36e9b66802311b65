"""Local worker processes (the default; no Ray needed)."""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Any

from cell.executor.base import (
    Executor,
    ExecutorError,
    ResultCallback,
    RetryCallback,
    UnitResult,
    WorkUnit,
    limit_threads,
    resolve,
    unit_keys,
)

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


def _init_worker(threads: int) -> None:
    limit_threads(threads)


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
            initargs=(self.threads,),
        )

    def map(
        self,
        units: Sequence[WorkUnit],
        *,
        on_result: ResultCallback | None = None,
        on_retry: RetryCallback | None = None,
    ) -> list[UnitResult]:
        keys = unit_keys(units)
        attempts = {u.key: 0 for u in units}
        done: dict[str, UnitResult] = {}
        pending = list(units)
        while pending:
            pool = self._pool()
            futures: dict[Future[tuple[Any, str]], WorkUnit] = {}
            try:
                with _thread_env(self.threads):  # spawn starts the workers during submit
                    for u in pending:
                        attempts[u.key] += 1
                        futures[pool.submit(_run_unit, u.fn, u.kwargs)] = u
                broken = False
                not_done = set(futures)
                while not_done:
                    finished, not_done = wait(not_done, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        u = futures[fut]
                        try:
                            value, worker = fut.result()
                        except BrokenProcessPool:
                            broken = True
                            continue
                        except Exception as exc:
                            raise ExecutorError(f"unit {u.key} failed: {type(exc).__name__}: {exc}") from exc
                        res = UnitResult(u.key, value, attempts[u.key], worker)
                        done[u.key] = res
                        if on_result:
                            on_result(res)
                    if broken:
                        break
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
            pending = [u for u in units if u.key not in done]
            for u in pending:
                if attempts[u.key] > self.max_retries:
                    raise ExecutorError(f"unit {u.key} lost its worker {attempts[u.key]} times; giving up")
                if on_retry:
                    on_retry(u.key, attempts[u.key], "worker process died")
        return [done[k] for k in keys]
