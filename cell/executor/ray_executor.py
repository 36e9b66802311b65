"""Ray executor (optional extra ``[ray]``): local Ray when no address is given."""

from __future__ import annotations

from collections.abc import Iterable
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
from cell.stop_request import raise_if_requested


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ExecutorError("the Ray executor needs Ray: pip install 'cell[ray]'") from None
    return ray


def _run_unit(fn: str, kwargs: dict[str, Any], threads: int) -> tuple[Any, str]:
    import ray

    limit_threads(threads)
    ctx = ray.get_runtime_context()
    return resolve(fn)(**kwargs), f"{ctx.get_node_id()[:8]}/{ctx.get_worker_id()[:8]}"


class RayExecutor(Executor):
    name = "ray"

    def __init__(self, workers: int, threads_per_worker: int, address: str | None, max_retries: int = 2) -> None:
        self.ray = _import_ray()
        self.workers = workers
        self.address = address
        self.threads = threads_per_worker
        self.max_retries = max_retries
        self._started = False
        if not self.ray.is_initialized():
            kwargs: dict[str, Any] = {"address": address, "include_dashboard": False, "log_to_driver": False}
            if address is None:
                kwargs["num_cpus"] = workers * threads_per_worker
            self.ray.init(**kwargs)
            self._started = True
        # retries are ours (max_retries=0) so that each one is seen and recorded in the run folder
        self._remote = self.ray.remote(num_cpus=threads_per_worker, max_retries=0)(_run_unit)

    def run(
        self,
        units: Iterable[WorkUnit],
        *,
        on_result: ResultCallback | None = None,
        on_retry: RetryCallback | None = None,
    ) -> int:
        ray = self.ray
        fresh = map(KeyCheck(), iter(units))
        attempts: dict[str, int] = {}
        in_flight: dict[Any, WorkUnit] = {}
        window = 2 * self._slots()
        n_done = 0

        def submit(u: WorkUnit) -> None:
            attempts[u.key] = attempts.get(u.key, 0) + 1
            in_flight[self._remote.remote(u.fn, u.kwargs, self.threads)] = u

        def fill() -> None:
            while len(in_flight) < window:
                u = next(fresh, None)
                if u is None:
                    return
                submit(u)

        fill()
        while in_flight:
            ready, _ = ray.wait(list(in_flight), num_returns=1)
            ref = ready[0]
            u = in_flight.pop(ref)
            try:
                value, worker = ray.get(ref)
            except (
                ray.exceptions.WorkerCrashedError,
                ray.exceptions.NodeDiedError,
                ray.exceptions.OwnerDiedError,
                ray.exceptions.ObjectLostError,
            ) as exc:
                if attempts[u.key] > self.max_retries:
                    raise ExecutorError(f"unit {u.key} lost its worker {attempts[u.key]} times; giving up") from exc
                if on_retry:
                    on_retry(u.key, attempts[u.key], type(exc).__name__)
                submit(u)
                continue
            except ray.exceptions.RayTaskError as exc:
                raise ExecutorError(f"unit {u.key} failed: {exc}") from exc
            n_done += 1
            if on_result:
                on_result(UnitResult(u.key, value, attempts.pop(u.key), worker))
            raise_if_requested()  # a stop whose raise was dropped ends the run once this result is in
            fill()
        return n_done

    def _slots(self) -> int:
        """Units that may run at once: on a cluster (an address) as many as its CPUs hold, read now
        (docs/scale-out.md says --workers only sizes a local Ray: a 256-CPU cluster ran 2 at a time),
        but at least ``workers``; a local Ray has ``workers``."""
        if self.address is None:
            return self.workers
        cpus = float(self.ray.cluster_resources().get("CPU", 0.0))
        return max(self.workers, int(cpus // max(1, self.threads)))

    def close(self) -> None:
        if self._started:
            self.ray.shutdown()
            self._started = False
