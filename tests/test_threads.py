"""The thread budget of a process (``cell.executor.threads``): what an executor gives a worker,
and what the stages' thread counts are capped at."""

from __future__ import annotations

import os

import pytest

from cell.errors import UserError
from cell.executor.base import limit_threads
from cell.executor.threads import BUDGET_VAR, budget, capped


def test_budget_is_the_cores_outside_a_worker_and_the_share_inside(monkeypatch) -> None:
    monkeypatch.delenv(BUDGET_VAR, raising=False)
    assert budget() == (os.cpu_count() or 1)
    assert capped(10_000) == budget() and capped(1) == 1
    import torch

    for var in (BUDGET_VAR, "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(var, "0")  # so that the test's changes are undone after it
    monkeypatch.setattr(torch, "set_num_threads", lambda n: None)  # keep the test process's threads
    limit_threads(1)  # what a local or Ray worker runs at start-up
    assert os.environ[BUDGET_VAR] == "1" and budget() == 1 and capped(2) == 1


@pytest.mark.parametrize("raw", ["two", "0", "-3", ""])
def test_a_bad_budget_names_the_variable_and_the_value(monkeypatch, raw) -> None:
    monkeypatch.setenv(BUDGET_VAR, raw)
    with pytest.raises(UserError, match=f"{BUDGET_VAR}={raw!r}"):
        budget()
