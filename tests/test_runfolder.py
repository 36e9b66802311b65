"""Run folder rows survive a crash; the summary is derived from the rows."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

from cell.config import CellConfig, load_config
from cell.experiment.metrics import compute_summary, summarize_run
from cell.experiment.runfolder import ATTEMPTS, CONFIG, RunFolder, RunFolderError, load_run, read_jsonl
from cell.types import AttemptRecord


def _rec(r: int, a: int, ok: bool, gt: bool | None, obj: str) -> AttemptRecord:
    rec = AttemptRecord(
        round_index=r,
        attempt_index=a,
        scene_seed=100 + r,
        verify_outcome="holding" if ok else "missed",
        ground_truth_success=gt,
        timings={"plan_wall_s": 0.1 * a, "attempt_sim_s": 5.0},
    )
    rec.verify_success = ok
    rec.extra.update(object=obj)
    return rec


def test_rows_survive_a_crash_mid_run(tmp_path):
    # A child process appends 3 attempts, starts a 4th line and dies without closing anything.
    code = textwrap.dedent(
        f"""
        import os
        from cell.experiment.runfolder import RunFolder
        from cell.types import AttemptRecord
        from cell.config import CellConfig
        rf = RunFolder({str(tmp_path)!r}, CellConfig())
        for i in range(3):
            rf.append_attempt(AttemptRecord(round_index=0, attempt_index=i + 1, scene_seed=7))
        rf._attempts.write('{{"round_index": 0, "attem')
        rf._attempts.flush()
        os._exit(9)
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 9, proc.stderr
    rows, warnings = read_jsonl(tmp_path / ATTEMPTS)
    assert [r["attempt_index"] for r in rows] == [1, 2, 3]
    assert warnings and "incomplete" in warnings[0]
    # the written config loads back to the same config
    assert load_config(tmp_path / CONFIG) == CellConfig()


def test_bad_line_in_the_middle_is_an_error(tmp_path):
    (tmp_path / ATTEMPTS).write_text('{"a": 1}\nnot json\n{"a": 2}\n')
    with pytest.raises(RunFolderError, match="line 2"):
        read_jsonl(tmp_path / ATTEMPTS)


def test_refuses_to_overwrite_a_run(tmp_path):
    RunFolder(tmp_path).close()
    with pytest.raises(RunFolderError, match="already holds a run"):
        RunFolder(tmp_path)


def test_summary_is_derived_from_the_rows(tmp_path):
    with RunFolder(tmp_path, CellConfig()) as rf:
        # round 0: 3 attempts, ground truth says 2 successes (verify said 3); 2 of 5 objects removed
        rf.append_attempt(_rec(0, 1, True, True, "a"))
        rf.append_attempt(_rec(0, 2, True, False, "b"))
        rf.append_attempt(_rec(0, 3, True, True, "b"))
        rf.append_round(
            {
                "round_index": 0,
                "scene_seed": 100,
                "objects_placed": 5,
                "objects_removed": 2,
                "end_state": "DONE",
                "end_reason": "max_consecutive_failures",
            }
        )
        # round 1: no ground truth -> verify outcome counts; removed not given -> successes
        rf.append_attempt(_rec(1, 1, False, None, "a"))
        rf.append_attempt(_rec(1, 2, True, None, "c"))
        rf.append_round({"round_index": 1, "scene_seed": 101, "objects_placed": 5, "end_state": "DONE"})
    s = summarize_run(tmp_path)
    assert s["attempts"] == 5 and s["successes"] == 3 and s["gsr"] == pytest.approx(3 / 5)
    assert s["gsr_verify"] == pytest.approx(4 / 5)
    assert s["verify_agrees_with_ground_truth"] == pytest.approx(2 / 3)
    assert s["objects_placed"] == 10 and s["objects_removed"] == 3 and s["dr"] == pytest.approx(0.3)
    assert [r["gsr"] for r in s["per_round"]] == [pytest.approx(2 / 3), pytest.approx(1 / 2)]
    b = s["per_object"]["b"]
    assert b == {"attempts": 2, "successes": 1, "gsr": 0.5, "gsr_ci": pytest.approx((0.0945312, 0.9054688))}
    assert s["timings"]["plan_wall_s"]["n"] == 5
    # the same numbers from the rows read back directly
    attempts, rounds, _ = load_run(tmp_path)
    assert compute_summary(attempts, rounds) == s
    RunFolder(tmp_path, resume=True).write_summary(s)
    assert json.loads((tmp_path / "summary.json").read_text())["gsr"] == pytest.approx(0.6)


def test_empty_run_has_no_rates(tmp_path):
    RunFolder(tmp_path).close()
    s = summarize_run(tmp_path)
    assert s["attempts"] == 0 and s["gsr"] is None and s["dr"] is None
