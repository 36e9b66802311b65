from __future__ import annotations

from pathlib import Path

import pytest

from cell.executor import ExecutorError, WorkUnit, derive_seed, make_executor


def _units(n: int, run_seed: int = 11) -> list[WorkUnit]:
    return [
        WorkUnit(f"round-{r:04d}", "cell.executor.probe:seeded_value", {"seed": derive_seed(run_seed, r)})
        for r in range(n)
    ]


def test_seed_derivation_is_stable_and_distinct() -> None:
    assert derive_seed(3, 0) == derive_seed(3, 0)
    assert len({derive_seed(3, r) for r in range(100)}) == 100
    assert derive_seed(3, 1) != derive_seed(4, 1)


def _values(fn: str, workers: int, n: int = 8) -> list[float]:
    units = [WorkUnit(f"round-{r:04d}", fn, {"run_seed": 11, "index": r}) for r in range(n)]
    with make_executor("local", workers=workers, threads_per_worker=1) as ex:
        return [r.value for r in ex.map(units)]


def test_results_do_not_depend_on_worker_count() -> None:
    with make_executor("local", workers=1, threads_per_worker=1) as ex1:
        one = ex1.map(_units(6))
    with make_executor("local", workers=2, threads_per_worker=1) as ex2:
        two = ex2.map(_units(6))
    assert [r.key for r in one] == [r.key for r in two]
    assert [r.value for r in one] == [r.value for r in two]
    # units that derive their seed in the worker, as the real ones do
    assert _values("cell.executor.probe:unit_value", 1) == _values("cell.executor.probe:unit_value", 2)


def test_the_comparison_catches_a_unit_that_depends_on_its_worker() -> None:
    # every worker process draws its own unseeded numbers: 1 and 2 workers cannot agree
    assert _values("cell.executor.probe:leaky_value", 1) != _values("cell.executor.probe:leaky_value", 2)


def test_killed_worker_is_retried_once_and_counted_once(tmp_path: Path) -> None:
    units = [
        WorkUnit(f"u{i}", "cell.executor.probe:die_once", {"marker_dir": str(tmp_path), "key": f"u{i}", "seed": i})
        if i == 1
        else WorkUnit(f"u{i}", "cell.executor.probe:seeded_value", {"seed": i})
        for i in range(4)
    ]
    retries: list[tuple[str, int, str]] = []
    seen: list[str] = []
    with make_executor("local", workers=2, threads_per_worker=1) as ex:
        res = ex.map(
            units, on_retry=lambda k, a, why: retries.append((k, a, why)), on_result=lambda r: seen.append(r.key)
        )
    assert [r.key for r in res] == ["u0", "u1", "u2", "u3"]
    assert sorted(seen) == ["u0", "u1", "u2", "u3"]  # each result delivered exactly once
    assert ("u1", 1, "worker process died") in retries
    assert res[1].attempts >= 2
    from cell.executor.probe import seeded_value

    assert res[1].value == seeded_value(1)


def test_unit_error_is_reported_with_its_key() -> None:
    with make_executor("local", workers=1, threads_per_worker=1) as ex, pytest.raises(ExecutorError, match="bad-unit"):
        ex.map([WorkUnit("bad-unit", "cell.executor.probe:fail", {"message": "nope"})])


def test_oversubscription_is_refused() -> None:
    import os

    with pytest.raises(ExecutorError, match="exceeds"):
        make_executor("local", workers=(os.cpu_count() or 1) + 1, threads_per_worker=1)


def test_unknown_executor() -> None:
    with pytest.raises(ExecutorError, match="unknown executor"):
        make_executor("slurm")


@pytest.mark.slow
def test_ray_gives_the_same_results_and_survives_a_killed_worker(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    with make_executor("local", workers=1, threads_per_worker=1) as ex:
        local = ex.map(_units(4))
    units = _units(4) + [
        WorkUnit("dies", "cell.executor.probe:die_once", {"marker_dir": str(tmp_path), "key": "dies", "seed": 5})
    ]
    retries: list[str] = []
    with make_executor("ray", workers=2, threads_per_worker=1) as ex:
        res = ex.map(units, on_retry=lambda k, a, why: retries.append(k))
    assert [r.value for r in res[:4]] == [r.value for r in local]
    assert retries == ["dies"] and res[4].attempts == 2


def test_duplicate_unit_keys_are_refused_by_name() -> None:
    units = [WorkUnit("round-0001", "cell.executor.probe:seeded_value", {"seed": 1})] * 2
    ex = make_executor("local", workers=1, threads_per_worker=1)
    with ex, pytest.raises(ExecutorError, match="round-0001"):
        ex.map(units)


def test_a_ray_cluster_runs_as_many_units_at_once_as_its_cpus_hold() -> None:
    """With --address and no --workers, a cluster ran 2 units at a time (the window was 2 x workers,
    workers defaulting to 1); docs/scale-out.md says --workers only sizes a local Ray."""
    from types import SimpleNamespace

    from cell.executor.ray_executor import RayExecutor

    ex = object.__new__(RayExecutor)
    ex.ray = SimpleNamespace(cluster_resources=lambda: {"CPU": 16.0})
    ex.workers, ex.threads = 1, 1
    for address, threads, want in ((None, 1, 1), ("HEAD:6379", 1, 16), ("HEAD:6379", 2, 8)):
        ex.address, ex.threads = address, threads
        assert ex._slots() == want, (address, threads)
    ex.workers = 40  # asked for more than the cluster holds now: as asked (nodes may join)
    assert ex._slots() == 40


def test_an_interrupt_stops_the_units_in_flight_instead_of_waiting_for_them(tmp_path: Path) -> None:
    """On SIGTERM (a service manager, docker stop) the pool waited for every running unit, whose
    results were then not kept: a long round held the exit past any grace period."""
    marker = tmp_path / "long.done"
    units = [
        WorkUnit("quick", "cell.executor.probe:seeded_value", {"seed": 1}),
        WorkUnit("long", "cell.executor.probe:sleep_then_mark", {"seconds": 6.0, "marker": str(marker)}),
    ]

    def interrupted(result: object) -> None:
        raise KeyboardInterrupt

    ex = make_executor("local", workers=2, threads_per_worker=1)
    with ex, pytest.raises(KeyboardInterrupt):
        ex.run(units, on_result=interrupted)
    import time

    time.sleep(7.0)  # past the long unit's end, had it gone on
    assert not marker.exists()


def _blame_units(marker_dir: Path, times: int) -> list[WorkUnit]:
    """u0 kills its worker ``times`` times; u1-u4 never do (two run beside it, two wait in the window)."""
    units = [
        WorkUnit(
            "u0",
            "cell.executor.probe:die_times",
            {"marker_dir": str(marker_dir), "key": "u0", "times": times, "seed": 0},
        )
    ]
    kw = {"marker_dir": str(marker_dir), "seconds": 1.5}
    return units + [WorkUnit(f"u{i}", "cell.executor.probe:counted_sleep", {**kw, "key": f"u{i}"}) for i in range(1, 5)]


def test_a_worker_death_is_charged_to_the_unit_it_ran_not_to_the_window(tmp_path: Path) -> None:
    """A worker's death was charged to every unit in the window, queued ones included (review 33d,
    F10): units that never started were recorded as 'worker process died', and an innocent unit
    could run out of retries and stop the run under its own name."""
    retries: list[tuple[str, int, str]] = []
    with make_executor("local", workers=2, threads_per_worker=1) as ex:
        res = ex.map(_blame_units(tmp_path, 2), on_retry=lambda k, a, why: retries.append((k, a, why)))
    assert retries == [("u0", 1, "worker process died"), ("u0", 2, "worker process died")]
    assert [r.attempts for r in res] == [3, 1, 1, 1, 1]
    # one death more than its retries: the run stops naming the unit that killed its worker
    retries.clear()
    (tmp_path / "again").mkdir()
    with make_executor("local", workers=2, threads_per_worker=1) as ex, pytest.raises(ExecutorError) as err:
        ex.map(_blame_units(tmp_path / "again", 3), on_retry=lambda k, a, why: retries.append((k, a, why)))
    assert "unit u0 lost its worker 3 times" in str(err.value)
    assert {k for k, _, _ in retries} == {"u0"}


def test_a_noted_stop_ends_the_run_once_the_finished_units_are_in(monkeypatch: pytest.MonkeyPatch) -> None:
    """A SIGTERM whose raise was dropped (in a callback) let a parallel run's parent wait on to the
    end. The executor looks once every unit that finished together is handed over: none of them is
    lost (a resume would run it again), and no further unit is taken."""
    import signal
    from concurrent.futures import ALL_COMPLETED

    import cell.executor.local as L
    from cell import stop_request

    real_wait = L.wait
    monkeypatch.setattr(L, "wait", lambda fs, return_when: real_wait(fs, return_when=ALL_COMPLETED))  # whole windows
    got: list[str] = []

    def on_result(res) -> None:  # type: ignore[no-untyped-def]
        got.append(res.key)
        stop_request.note(signal.SIGTERM)  # as the handler does, its raise lost

    try:
        with make_executor("local", workers=1, threads_per_worker=1) as ex, pytest.raises(stop_request.Terminated):
            ex.run(_units(8, 3), on_result=on_result)
    finally:
        stop_request.clear()
    assert sorted(got) == ["round-0000", "round-0001"]  # the first window (2 x 1 worker), both kept
