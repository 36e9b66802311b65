"""Run independent units of work (dataset shards, evaluation rounds) on local processes or Ray.

Results never depend on the executor or the worker count: a unit carries everything it needs
(including its seed, derived from the run seed and the unit index), and the caller orders
results by unit key. A worker that dies has its unit retried; every retry is reported.
"""

from cell.executor.base import Executor, ExecutorError, UnitResult, WorkUnit, derive_seed
from cell.executor.factory import make_executor

__all__ = ["Executor", "ExecutorError", "UnitResult", "WorkUnit", "derive_seed", "make_executor"]
