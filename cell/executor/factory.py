"""``make_executor``: an executor by name (local processes or Ray)."""

from __future__ import annotations

from cell.executor.base import Executor, ExecutorError, thread_budget
from cell.executor.local import LocalExecutor


def make_executor(
    kind: str = "local",
    *,
    workers: int = 1,
    threads_per_worker: int | None = None,
    address: str | None = None,
    max_retries: int = 2,
    allow_oversubscribe: bool = False,
) -> Executor:
    if workers < 1:
        raise ExecutorError(f"workers must be >= 1, got {workers}")
    if kind == "local":
        threads = thread_budget(workers, threads_per_worker, allow_oversubscribe=allow_oversubscribe)
        return LocalExecutor(workers=workers, threads_per_worker=threads, max_retries=max_retries)
    if kind == "ray":
        from cell.executor.ray_executor import RayExecutor  # imports ray only when asked for

        threads = threads_per_worker or 1
        return RayExecutor(workers=workers, threads_per_worker=threads, address=address, max_retries=max_retries)
    raise ExecutorError(f"unknown executor {kind!r}; choose 'local' or 'ray'")
