"""The clutter-removal metrics from a run folder's rows (cell.experiment.metrics), by hand-counted
rows: which label counts as a success, GSR and DR per run, round and object, the Wilson interval
against its known values, round endings and the recovered-event counts."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import pytest

from cell.experiment.metrics import (
    GROUND_TRUTH,
    MIXED,
    VERIFY,
    attempt_success,
    compute_summary,
    end_kind,
    label_source_of,
    round_rows_from_attempts,
    summarize_run,
    verify_success,
    wilson_interval,
)


def _attempt(round_index: int, gt: bool | None, verify: bool, obj: str = "box", **extra: Any) -> dict[str, Any]:
    row: dict[str, Any] = {"round_index": round_index, "verify_success": verify, "extra": {"object": obj, **extra}}
    if gt is not None:
        row["ground_truth_success"] = gt
    return row


def test_ground_truth_decides_a_success_where_there_is_one() -> None:
    assert attempt_success(_attempt(0, True, False)) is True
    assert attempt_success(_attempt(0, False, True)) is False
    assert attempt_success(_attempt(0, None, True)) is True
    assert attempt_success(_attempt(0, None, False)) is False


def test_verify_verdict_of_old_rows_is_read_from_extra() -> None:
    assert verify_success({"extra": {"success": True}}) is True
    assert verify_success({"extra": {"success": False}}) is False
    assert verify_success({}) is False
    assert verify_success({"verify_success": False, "extra": {"success": True}}) is False


def test_label_source() -> None:
    assert label_source_of(0, 0) is None
    assert label_source_of(3, 3) == GROUND_TRUTH
    assert label_source_of(0, 3) == VERIFY
    assert label_source_of(1, 3) == MIXED


@pytest.mark.parametrize(
    ("k", "n", "low", "high"),
    # reference values of the 95% Wilson score interval (Wilson 1927; e.g. Newcombe 1998, table I)
    [(81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611), (20, 20, 0.8389, 1.0)],
)
def test_wilson_interval_matches_published_values(k: int, n: int, low: float, high: float) -> None:
    lo, hi = wilson_interval(k, n)  # type: ignore[misc]
    assert lo == pytest.approx(low, abs=6e-5) and hi == pytest.approx(high, abs=6e-5)


def test_wilson_interval_edges() -> None:
    assert wilson_interval(0, 0) is None and wilson_interval(1, -1) is None
    assert wilson_interval(1, 1) == pytest.approx((0.2065, 1.0), abs=6e-5)
    # unclamped, k = n and k = 0 overshoot [0, 1] by a rounding error for hundreds of n
    assert all(wilson_interval(n, n)[1] <= 1.0 and wilson_interval(0, n)[0] >= 0.0 for n in range(1, 300))  # type: ignore[index]
    lo, hi = wilson_interval(85, 100)  # type: ignore[misc]
    assert 0.0 < lo < 0.85 < hi < 1.0 and math.isclose(hi - lo, 0.14, abs_tol=0.01)  # the README's +-7 points
    lo99, hi99 = wilson_interval(85, 100, z=2.5758)  # type: ignore[misc]
    assert lo99 < lo and hi99 > hi


def test_round_rows_count_attempts_successes_and_verify_separately() -> None:
    rows = round_rows_from_attempts([_attempt(0, True, True), _attempt(0, False, True), _attempt(2, None, True)])
    assert rows == {
        0: {"attempts": 2, "successes": 1, "verify_successes": 2},
        2: {"attempts": 1, "successes": 1, "verify_successes": 1},
    }


@pytest.mark.parametrize(
    ("state", "reason", "kind"),
    [
        ("DONE", "area_clear: no object left", "area_clear"),
        ("DONE", "max_consecutive_failures: 3 in a row", "max_consecutive_failures"),
        ("FAULT", "fault: PlanningError: no path", "fault: PlanningError"),
        ("FAULT", "fault: PlanningError: no path: joint 3 at its limit", "fault: PlanningError"),
        ("FAULT", "fault:SafetyStopError", "fault: SafetyStopError"),
        ("SKIPPED", "scene: could not place", "skipped"),
        ("DONE", None, "done"),
        (None, "", "unknown"),
        ("FAULT", "object_lost: the target left the work area", "object_lost"),
    ],
)
def test_end_kind(state: str | None, reason: str | None, kind: str) -> None:
    assert end_kind(state, reason) == kind


def _run() -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    attempts = [
        _attempt(0, True, True, "mug"),
        _attempt(0, False, True, "mug"),
        _attempt(0, True, True, "box", approach_contact={"closed_early_m": 0.01}),
        _attempt(1, False, False, "box"),
    ]
    attempts[0]["timings"] = {"plan": 1.0, "score": 0.2}
    attempts[1]["timings"] = {"plan": 3.0}
    attempts[3]["transitions"] = [{"outcome": "protective_stop"}, {"outcome": "ok"}, {"outcome": "contact"}]
    rounds = [
        # 3 removed while 2 attempts succeeded: one was pushed out of the work area (the row's count wins)
        {"round_index": 0, "scene_seed": 7, "objects_placed": 3, "objects_removed": 3, "end_state": "DONE"},
        {"round_index": 1, "scene_seed": 8, "objects_placed": 2, "end_state": "FAULT", "end_reason": "fault: X"},
        {"round_index": 2, "scene_seed": 9, "objects_placed": 0, "objects_removed": 0, "end_state": "SKIPPED"},
    ]
    return attempts, rounds


def test_summary_counts_by_hand() -> None:
    s = compute_summary(*_run())
    assert (s["rounds"], s["rounds_skipped"], s["attempts"]) == (3, 1, 4)
    assert (s["successes"], s["gsr"], s["gsr_verify"]) == (2, 0.5, 0.75)
    assert s["label_source"] == GROUND_TRUTH
    assert s["verify_agrees_with_ground_truth"] == 0.75  # attempts 0, 2 and 3 agree, 1 does not
    # round 1 has no objects_removed: its successes (none) stand in
    assert (s["objects_placed"], s["objects_removed"], s["dr"]) == (5, 3, 0.6)
    assert s["gsr_ci"] == wilson_interval(2, 4) and s["dr_ci"] == wilson_interval(3, 5)
    assert s["dr_mean_over_rounds"] == pytest.approx(0.5)  # rounds 0 and 1; the skipped round has no DR
    assert s["per_round"] == [
        {"round_index": 0, "scene_seed": 7, "attempts": 3, "successes": 2, "gsr": 2 / 3, "objects_placed": 3,
         "objects_removed": 3, "dr": 1.0, "end_state": "DONE", "end_reason": None, "objects_left": None},
        {"round_index": 1, "scene_seed": 8, "attempts": 1, "successes": 0, "gsr": 0.0, "objects_placed": 2,
         "objects_removed": 0, "dr": 0.0, "end_state": "FAULT", "end_reason": "fault: X", "objects_left": None},
        {"round_index": 2, "scene_seed": 9, "attempts": 0, "successes": 0, "gsr": None, "objects_placed": 0,
         "objects_removed": 0, "dr": None, "end_state": "SKIPPED", "end_reason": None, "objects_left": None},
    ]  # fmt: skip
    assert list(s["per_object"]) == ["box", "mug"]
    assert s["per_object"]["mug"] == {"attempts": 2, "successes": 1, "gsr": 0.5, "gsr_ci": wilson_interval(1, 2)}
    assert s["per_object"]["box"] == {"attempts": 2, "successes": 1, "gsr": 0.5, "gsr_ci": wilson_interval(1, 2)}
    assert s["timings"]["plan"] == {"mean": 2.0, "median": 2.0, "max": 3.0, "n": 2}
    assert s["timings"]["score"] == {"mean": 0.2, "median": 0.2, "max": 0.2, "n": 1}
    assert list(s["timings"]) == ["plan", "score"]
    assert s["recovered"] == {"contact": 1, "protective_stop": 1, "object_lost": 0, "closed_early": 1}


def test_more_removed_than_placed_is_reported_not_a_crash() -> None:
    """An operator who typed 2 objects for a round that delivered 3: before, the DR interval raised a
    math domain error and no summary was written. The rate is kept as counted and said to be wrong."""
    assert wilson_interval(3, 2) is None and wilson_interval(-1, 2) is None
    rounds = [{"round_index": 0, "objects_placed": 2, "objects_removed": 3, "end_state": "DONE"}]
    attempts = [_attempt(0, None, True) for _ in range(3)]
    s = compute_summary(attempts, rounds)
    assert s["dr"] == 1.5 and s["dr_ci"] is None
    assert s["warnings"] == [
        "round 0: 3 objects removed of 2 placed (a wrong count of placed objects, or a release that "
        "counted nothing): its DR is over 100%"
    ]
    assert "warnings" not in compute_summary(*_run())
    rounds.append({"round_index": 1, "objects_placed": 0, "objects_removed": 1, "end_state": "DONE"})
    s = compute_summary([*attempts, _attempt(1, None, True)], rounds)
    assert s["warnings"][1].endswith("it has no DR") and s["dr_ci"] is None


def test_summary_has_these_fields_and_no_others() -> None:
    assert set(compute_summary(*_run())) == {
        "rounds", "rounds_skipped", "attempts", "label_source", "successes", "gsr", "gsr_ci", "gsr_verify",
        "verify_agrees_with_ground_truth", "objects_placed", "objects_removed", "dr", "dr_ci",
        "dr_mean_over_rounds", "per_round", "per_object", "timings", "recovered",
    }  # fmt: skip


def test_summarize_run_reads_the_folder_and_keeps_its_warnings(tmp_path: Path) -> None:
    attempts, rounds = _run()
    folder = tmp_path / "run"
    folder.mkdir()
    with (folder / "attempts.jsonl").open("w") as f:
        for i, row in enumerate(attempts):
            f.write(json.dumps({**row, "attempt_index": i}) + "\n")
        f.write('{"torn": ')  # a run cut mid-write: the torn last line is a warning, not an error
    fields = ["round_index", "scene_seed", "objects_placed", "objects_removed", "end_state", "end_reason"]
    with (folder / "rounds.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rounds:
            w.writerow({k: r.get(k, "") for k in fields})
    s = summarize_run(folder)
    assert (s["attempts"], s["rounds"], s["successes"]) == (4, 3, 2)
    assert s["warnings"] and any("attempts.jsonl" in str(w) for w in s["warnings"])


def test_summary_of_a_real_cell_uses_verify() -> None:
    attempts = [_attempt(0, None, True), _attempt(0, None, False), _attempt(0, None, True)]
    rounds = [{"round_index": 0, "objects_placed": 3}]
    s = compute_summary(attempts, rounds)
    assert s["label_source"] == VERIFY and s["successes"] == 2 and s["gsr"] == pytest.approx(2 / 3)
    assert s["verify_agrees_with_ground_truth"] is None
    assert s["objects_removed"] == 2 and s["dr"] == pytest.approx(2 / 3)


def test_summary_of_nothing() -> None:
    s = compute_summary([], [])
    assert (s["attempts"], s["gsr"], s["dr"], s["gsr_ci"], s["dr_mean_over_rounds"]) == (0, None, None, None, None)
    assert s["label_source"] is None and s["per_object"] == {} and s["recovered"]["closed_early"] == 0


def test_an_attempt_without_an_object_name_counts_as_unknown() -> None:
    s = compute_summary([{"round_index": 0, "ground_truth_success": True}], [{"round_index": 0}])
    assert s["per_object"]["unknown"]["attempts"] == 1 and s["objects_placed"] == 0 and s["dr"] is None


def test_attempts_of_an_unfinished_round_are_left_out_and_said() -> None:
    """A review's folder of an interrupted run: round 1's 3 attempts (no rounds.csv row) counted
    towards GSR (100%) but their objects towards no DR; --resume later drops them."""
    rounds = [{"round_index": 0, "objects_placed": 2, "objects_removed": 1, "end_state": "DONE"}]
    attempts = [_attempt(0, True, True), _attempt(0, False, False), *[_attempt(1, True, True) for _ in range(3)]]
    s = compute_summary(attempts, rounds)
    assert (s["attempts"], s["successes"], s["gsr"], s["dr"]) == (2, 1, 0.5, 0.5)
    assert s["warnings"] == [
        "3 attempt rows of round(s) 1 that did not finish (no row in rounds.csv: an interrupted run) are left "
        "out of the rates; cell run --resume re-runs those rounds"
    ]


def test_rows_without_any_label_are_left_out_not_counted_as_failures() -> None:
    rounds = [{"round_index": 0, "objects_placed": 2, "objects_removed": 2, "end_state": "DONE"}]
    bare = [{"round_index": 0, "extra": {"object": "box"}} for _ in range(2)]
    s = compute_summary([*bare, _attempt(0, True, True)], rounds)
    assert (s["attempts"], s["gsr"]) == (1, 1.0)  # was 3 attempts, GSR 33%
    assert "2 attempt rows carry no label" in s["warnings"][0]
