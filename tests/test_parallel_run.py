"""`cell run --workers N`: rounds as executor units give the same metrics whatever the worker
count, and a worker killed mid-run has its round retried, recorded and counted once."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cell.cli import app
from cell.config import load_config
from cell.executor.probe import DIE_ONCE_ENV
from cell.experiment.parallel import RETRIES, round_key
from cell.experiment.runfolder import load_run

METRICS = (
    "rounds",
    "attempts",
    "successes",
    "gsr",
    "gsr_verify",
    "dr",
    "objects_placed",
    "objects_removed",
    "per_round",
    "per_object",
)


def _run(out: Path, workers: int) -> dict:
    args = ["run", "--protocol", "single", "--objects", "1", "--rounds", "2", "--seed", "5"]
    args += ["--scorer", "antipodal", "--max-attempts", "2", "--no-rerun", "--out", str(out)]
    args += ["--workers", str(workers), "--executor", "local"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    return json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_two_workers_match_one_and_a_killed_worker_is_retried_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    one = _run(tmp_path / "w1", 1)
    assert one["rounds"] == 2 and one["attempts"] >= 2 and one["retries"] == 0
    # the run says what scored it, and its config the precision `auto` resolved to (#17)
    assert one["scoring_engine"] == "numpy (no network)"
    assert load_config(tmp_path / "w1" / "config.toml").scoring.precision in ("fp32", "bf16")
    assert not (tmp_path / "w1" / RETRIES).exists()
    # round 1's worker SIGKILLs itself the first time it starts that round
    monkeypatch.setenv(DIE_ONCE_ENV, f"{tmp_path}|{round_key(1)}")
    two = _run(tmp_path / "w2", 2)
    assert (tmp_path / f"{round_key(1)}.started").exists()  # the kill really happened
    assert {k: two[k] for k in METRICS} == {k: one[k] for k in METRICS}
    assert two["workers"] == 2 and two["retries"] >= 1
    retried = [json.loads(ln) for ln in (tmp_path / "w2" / RETRIES).read_text().splitlines()]
    assert round_key(1) in {r["unit"] for r in retried}
    # each round written once, in round order; attempt rows neither lost nor duplicated
    a1, r1, _ = load_run(tmp_path / "w1")
    a2, r2, _ = load_run(tmp_path / "w2")
    assert [r["round_index"] for r in r2] == [0, 1]
    assert [r["scene_seed"] for r in r2] == [5, 6]
    keys = [(a["round_index"], a["attempt_index"]) for a in a2]
    assert len(set(keys)) == len(keys) == len(a1)
    assert keys == [(a["round_index"], a["attempt_index"]) for a in a1]
    names = sorted(p.name for p in (tmp_path / "w2" / "executions").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "w1" / "executions").iterdir())
    for a in a2:
        assert (tmp_path / "w2" / a["extra"]["execution_file"]).is_file()


def test_bad_executor_is_refused(tmp_path: Path) -> None:
    def err(extra: list[str]) -> str:
        args = ["run", "--protocol", "single", "--rounds", "1", "--scorer", "antipodal", "--no-rerun", *extra]
        res = CliRunner().invoke(app, args)
        assert res.exit_code != 0
        return str(res.exception or res.output)

    assert "--executor 'slurm'" in err(["--out", str(tmp_path / "x"), "--executor", "slurm"])
    assert "with --executor ray" in err(["--out", str(tmp_path / "y"), "--address", "h:6379", "--workers", "2"])
    assert not (tmp_path / "x" / "attempts.jsonl").exists()
    assert "exceeds" in err(["--out", str(tmp_path / "z"), "--workers", str((os.cpu_count() or 1) + 1)])
    assert not (tmp_path / "z").exists()


def test_the_folder_stays_locked_while_its_last_summary_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The lock was let go before the recording merge and the final summary: a second --resume got
    in and ran, and the summary then counted 2 rounds while its digests covered 3."""
    import cell.experiment.metrics as M
    from cell.experiment.runfolder import RunFolderError, folder_lock

    seen: list[str] = []
    real = M.summarize_run

    def summarize(out: Path) -> dict:
        try:
            with folder_lock(out):
                seen.append("free")
        except RunFolderError:
            seen.append("locked")
        return real(out)

    monkeypatch.setattr(M, "summarize_run", summarize)
    _run(tmp_path / "w", 2)
    assert seen and set(seen) == {"locked"}, seen


def test_the_summary_is_not_recomputed_after_every_round(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """summary.json was recomputed from every row after every round: quadratic in the run (25 min
    of the parent's time over 2,000 rounds). Rounds landing in a burst share one summary; the rows
    of each are written at once."""
    import cell.experiment.metrics as M
    from cell.config import CellConfig
    from cell.experiment.parallel import _OrderedWriter
    from cell.experiment.runfolder import RunFolder

    calls: list[int] = []
    monkeypatch.setattr(M, "summarize_run", lambda out: calls.append(1) or {"rounds": len(calls)})
    with RunFolder(tmp_path / "r", CellConfig()) as folder:
        w = _OrderedWriter(folder, "antipodal", None)
        for r in range(20):
            w.add(r, {"files": {}, "transitions": [], "attempts": [], "round": {"round_index": r, "scorer": "x"}})
    assert len(calls) == 1  # the first round's; the run's end writes the last
    assert len((tmp_path / "r" / "rounds.csv").read_text().splitlines()) == 21  # header + every round


def _value(r: int) -> dict:
    """A finished round as a unit returns it: rows (with a float, a nested list) and its files."""
    attempt = {"round_index": r, "attempt_index": 0, "score": 0.1 * r, "extra": {"execution_file": f"x{r}"}}
    return {
        "files": {f"executions/r{r:03d}_a000.npz": bytes([r]) * 100, f"recordings/{round_key(r)}.rrd": b"rrd%d" % r},
        "transitions": [{"round_index": r, "to": "PERCEIVE", "t": 1 / 3}],
        "attempts": [attempt],
        "round": {"round_index": r, "scorer": "x", "attempts": 1, "successes": r % 2},
    }


def test_a_round_that_waits_for_a_lower_one_waits_on_disk_and_a_kill_loses_it_not(tmp_path: Path) -> None:
    """Rounds that finished before a slow lower one were held in the parent's memory until it
    landed (review 33d, F5): a kill lost them all and a resume ran them again. They wait in the
    folder's spool, whole, and land later in round order, byte for byte as if written at once."""
    from cell.config import CellConfig
    from cell.experiment import spool
    from cell.experiment.parallel import _OrderedWriter
    from cell.experiment.runfolder import RunFolder

    names = ("rounds.csv", "attempts.jsonl", "transitions.jsonl")
    with RunFolder(tmp_path / "ref", CellConfig()) as folder:
        w = _OrderedWriter(folder, "antipodal", None)
        for r in range(4):
            w.add(r, _value(r))
    with RunFolder(tmp_path / "cut", CellConfig()) as folder:
        w = _OrderedWriter(folder, "antipodal", None)
        for r in (3, 1, 2):  # round 0 is slow; the parent is then killed
            w.add(r, _value(r))
    cut = tmp_path / "cut"
    assert len((cut / "rounds.csv").read_text().splitlines()) == 1  # header only: round 0 never came
    assert spool.scan(cut, frozenset()) == {1, 2, 3}  # finished and kept, whole
    assert (cut / "pending" / round_key(3) / "files" / "executions" / "r003_a000.npz").read_bytes() == bytes([3]) * 100
    # a resume takes them in once round 0 lands (the parent holds their indices only)
    with RunFolder(cut, CellConfig(), resume=True) as folder:
        w = _OrderedWriter(folder, "antipodal", None, spooled=spool.scan(cut, frozenset()))
        w.add(0, _value(0))
    for name in names:
        assert (cut / name).read_bytes() == (tmp_path / "ref" / name).read_bytes(), name
    for r in range(4):
        assert (cut / f"recordings/{round_key(r)}.rrd").read_bytes() == b"rrd%d" % r
    assert not (cut / "pending").exists() or not any((cut / "pending").iterdir())


def test_a_spool_entry_left_by_a_kill_after_its_rows_were_written_is_not_taken_twice(tmp_path: Path) -> None:
    from cell.experiment import spool

    spool.put(tmp_path, 0, {"transitions": "", "attempts": "", "round": "0\r\n"}, {})
    spool.put(tmp_path, 1, {"transitions": "", "attempts": "", "round": "1\r\n"}, {})
    (tmp_path / "pending" / f".{round_key(2)}.tmp").mkdir()  # torn: killed while spooling
    assert spool.scan(tmp_path, frozenset({0})) == {1}
    assert sorted(p.name for p in (tmp_path / "pending").iterdir()) == [round_key(1)]
    with pytest.raises(ValueError, match="not under"):
        spool.put(tmp_path, 3, {}, {"../../elsewhere.npz": b""})
